#!/usr/bin/env bash
# Makes the certificates of a two-machine Fovea setup with the openssl command-line tool: a site CA
# that signs the server's certificate and one operator's (mutual TLS, see README "Security").
#   scripts/make_certs.sh DIR [SERVER_NAME]
#     DIR          written: ca.pem, ca.key, server.pem, server.key, operator.pem, operator.key
#                  (keys mode 600; ca.key stays on the machine that signs, never on the robot site)
#     SERVER_NAME  the server's host name or IP address as the operators connect to it (default
#                  localhost); an IPv4/IPv6 address goes into the SAN as IP, a name as DNS
#   --operator NAME  the operator certificate's CN and DNS SAN (default "operator"), the name the
#                  server's tls.allowed_operators lists; written as NAME.pem / NAME.key. With an
#                  existing DIR/ca.pem + ca.key the CA is kept, and with --operator the server's
#                  certificate too (unless missing): that is how a second operator is added.
#   --days N       validity of the server and operator certificates (default 825)
#   --ca-days N    validity of the CA (default 3650)
# Install: server site /etc/fovea/tls/{ca.pem,server.pem,server.key}, operator site
# /etc/fovea/tls/{ca.pem,operator.pem,operator.key}, keys owned by the daemon's user, mode 600.
set -euo pipefail

usage() { sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit "${1:-2}"; }

operator=operator days=825 ca_days=3650 operator_only=0
args=()
while [[ $# -gt 0 ]]; do
  case $1 in
    --operator) [[ $# -ge 2 ]] || usage; operator=$2; operator_only=1; shift 2 ;;
    --days) [[ $# -ge 2 ]] || usage; days=$2; shift 2 ;;
    --ca-days) [[ $# -ge 2 ]] || usage; ca_days=$2; shift 2 ;;
    -h|--help) usage 0 ;;
    -*) echo "make_certs.sh: unknown option $1" >&2; usage ;;
    *) args+=("$1"); shift ;;
  esac
done
[[ ${#args[@]} -ge 1 && ${#args[@]} -le 2 ]] || usage
dir=${args[0]}
server_name=${args[1]:-localhost}
command -v openssl > /dev/null || { echo "make_certs.sh: the openssl command is missing (apt-get install openssl)" >&2; exit 1; }
[[ $operator =~ ^[A-Za-z0-9][A-Za-z0-9._-]*$ ]] ||
  { echo "make_certs.sh: --operator '$operator': use letters, digits, '.', '_' and '-'" >&2; exit 2; }
for n in "$days" "$ca_days"; do
  [[ $n =~ ^[1-9][0-9]*$ ]] || { echo "make_certs.sh: '$n' is not a number of days" >&2; exit 2; }
done

# An IP address (v4 dotted quad or anything with a colon) goes into the SAN as IP, a name as DNS.
if [[ $server_name =~ ^[0-9]{1,3}(\.[0-9]{1,3}){3}$ || $server_name == *:* ]]; then
  server_san="IP:$server_name"
elif [[ $server_name =~ ^[A-Za-z0-9]([A-Za-z0-9.-]*[A-Za-z0-9])?$ ]]; then
  server_san="DNS:$server_name"
else
  echo "make_certs.sh: SERVER_NAME '$server_name' is neither a host name nor an IP address" >&2
  exit 2
fi

mkdir -p "$dir"
umask 077  # keys are created private; certificates are made readable below
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2> /dev/null; chmod 600 "$1"; }

if [[ -f $dir/ca.pem && -f $dir/ca.key ]]; then
  echo "make_certs.sh: using the existing CA in $dir"
else
  key "$dir/ca.key"
  openssl req -x509 -new -key "$dir/ca.key" -sha256 -days "$ca_days" -subj "/CN=Fovea site CA" \
    -addext "basicConstraints=critical,CA:TRUE,pathlen:0" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$dir/ca.pem"
  chmod 644 "$dir/ca.pem"
fi

# sign NAME CN SAN EXTENDED_KEY_USAGE: NAME.key and NAME.pem signed by the CA.
sign() {
  local name=$1 cn=$2 san=$3 eku=$4
  key "$dir/$name.key"
  openssl req -new -key "$dir/$name.key" -subj "/CN=$cn" -out "$tmp/$name.csr"
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=%s\nsubjectAltName=%s\n' \
    "$eku" "$san" > "$tmp/$name.ext"
  openssl x509 -req -in "$tmp/$name.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" -CAcreateserial -CAserial "$tmp/ca.srl" \
    -days "$days" -sha256 -extfile "$tmp/$name.ext" -out "$dir/$name.pem" 2> /dev/null
  chmod 644 "$dir/$name.pem"
}

if [[ $operator_only == 0 || ! -f $dir/server.pem ]]; then
  sign server "$server_name" "$server_san" serverAuth
  echo "make_certs.sh: $dir/server.pem for $server_san"
fi
sign "$operator" "$operator" "DNS:$operator" clientAuth
echo "make_certs.sh: $dir/$operator.pem for operator '$operator'"
openssl verify -CAfile "$dir/ca.pem" "$dir/server.pem" "$dir/$operator.pem" > /dev/null
