#!/usr/bin/env python3
"""Attack bench (issue 13): the real remote_server and a legitimate F2 operator_client on loopback,
with a hostile protocol-aware peer attacking in phases. Reports the operator's fps in each phase,
the server's RSS before and after a send-queue flood, and the time from a restarted server
accepting to the operator's first frame.

  python3 tests/net/attack_bench.py --build build --map ../shared/data/pcl/office1.pcd [--port 26300]

Ports PORT..PORT+6. Prints one JSON object (and a table on stderr).
"""
import argparse, json, os, random, resource, signal, socket, struct, subprocess, sys, tempfile, time, zlib

VERSION = 2
T_HELLO, T_WELCOME, T_GAZE, T_PING, T_ERROR, T_STREAM_HELLO = 1, 2, 5, 8, 15, 17


def frame(msg_type, payload):
    h = b"FV" + bytes([VERSION, msg_type]) + b"\0\0\0\0" + struct.pack("<I", len(payload))
    return h + struct.pack("<I", zlib.crc32(payload, zlib.crc32(h))) + payload


def s16(text):
    b = text.encode()
    return struct.pack("<H", len(b)) + b


def hello(name, profile="F2"):
    return frame(T_HELLO, struct.pack("<H", VERSION) + s16(name) + struct.pack("<I", 0) + s16(profile))


def gaze(seq, head_cm, direction):
    return frame(T_GAZE, struct.pack("<Qq", seq, 0) + struct.pack("<3d", *head_cm) + struct.pack("<4d", 0, 0, 0, 1)
                 + struct.pack("<3d", *direction))


def read_frame(s):
    head = b""
    while len(head) < 16:
        c = s.recv(16 - len(head))
        if not c:
            return None, None
        head += c
    n = struct.unpack("<I", head[8:12])[0]
    body = b""
    while len(body) < n:
        c = s.recv(n - len(body))
        if not c:
            return None, None
        body += c
    return head[3], body


def connect(port, rcvbuf=None):
    s = socket.socket()
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.settimeout(3)
    s.connect(("127.0.0.1", port))
    return s


def handshake(port, name, profile="F2", rcvbuf=None):
    s = connect(port, rcvbuf)
    s.sendall(hello(name, profile))
    t, body = read_frame(s)
    if t != T_WELCOME:
        s.close()
        return None, None
    return s, struct.unpack("<Q", body[2:10])[0]


class Legit:
    """operator_client with 0.25 s statistics lines read as they are written."""

    def __init__(self, binary, port, out):
        self.path = out
        self.p = subprocess.Popen([binary, "--server", f"127.0.0.1:{port}", "--profile", "F2", "--stats-out", out,
                                   "--set", "output.stats_interval_s=0.1", "--log-level", "warn"],
                                  stderr=subprocess.DEVNULL)
        self.pos = 0
        self.lines = []  # (wall time seen, json)

    def poll(self):
        try:
            with open(self.path) as f:
                f.seek(self.pos)
                data = f.read()
                cut = data.rfind("\n") + 1
                self.pos += cut
        except FileNotFoundError:
            return
        now = time.time()
        for line in data[:cut].splitlines():
            self.lines.append((now, json.loads(line)))

    def fps_between(self, t0, t1):
        frames = sum(j["frames"] for t, j in self.lines if t0 < t <= t1 and not j.get("summary"))
        return frames / (t1 - t0)  # lines are stamped when read, every 10 ms

    def stop(self):
        self.p.send_signal(signal.SIGINT)
        self.p.wait(timeout=10)


def rss_mb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return 0.0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--build", default="build")
    ap.add_argument("--map", required=True)
    ap.add_argument("--port", type=int, default=26300)
    ap.add_argument("--phase-s", type=float, default=4.0)
    ap.add_argument("--phases", default="", help="comma-separated subset (default: all), e.g. ping_flood_no_read,restart")
    args = ap.parse_args()
    port, bindir = args.port, os.path.join(args.build, "bin")
    tmp = tempfile.mkdtemp()
    server_log = open(os.path.join(tmp, "server.log"), "w+")

    def start_server():
        def limit():  # few descriptors, so the exhaustion phase reaches EMFILE
            resource.setrlimit(resource.RLIMIT_NOFILE, (256, 256))
        server_log.seek(0, 2)
        mark = server_log.tell()
        config = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "config", "server.yaml")
        p = subprocess.Popen([os.path.join(bindir, "remote_server"), "--config", config, "--map", args.map, "--port", str(port),
                              "--set", "server.listen_address=127.0.0.1", "--set", "server.max_operators=4",
                              "--set", "server.idle_timeout_s=2", "--log-level", "info"],
                             stderr=server_log, preexec_fn=limit)
        while True:
            server_log.seek(mark)
            if "serving:" in server_log.read():
                return p, time.time()
            if p.poll() is not None:
                server_log.seek(mark)
                sys.exit("remote_server exited at start: " + server_log.read()[-500:])
            time.sleep(0.01)

    server, _ = start_server()
    legit = Legit(os.path.join(bindir, "operator_client"), port, os.path.join(tmp, "legit.jsonl"))
    results = {}

    wanted = set(filter(None, args.phases.split(",")))

    def phase(name, attack):
        if wanted and name not in wanted and not name.startswith("baseline"):
            return
        t0 = time.time()
        end = t0 + args.phase_s
        state = {}
        while time.time() < end:
            attack(state)
            legit.poll()
            time.sleep(0.01)
        legit.poll()
        time.sleep(0.3)
        legit.poll()
        results[name] = {"operator_fps": round(legit.fps_between(t0 + 0.5, end), 1),
                         "server_alive": server.poll() is None}
        results[name].update(state.get("extra", {}))
        print(f"{name:28s} fps {results[name]['operator_fps']:5.1f}  alive {results[name]['server_alive']}"
              f"  {state.get('extra', '')}", file=sys.stderr)

    for _ in range(300):  # the operator connects and streams
        legit.poll()
        time.sleep(0.01)

    phase("baseline", lambda st: None)

    def extreme_gaze(st):
        for head, d in (([0, 0, 0], [1e200, 0, 0]), ([1e30, 0, 0], [1, 0, 0]), ([0, 0, 0], [1e-300, 0, 0])):
            try:
                s, _ = handshake(port, "extreme")
                if s:
                    s.sendall(gaze(1, head, d))
                    s.close()
            except OSError:
                pass
        st.setdefault("extra", {})["attempts"] = st.get("extra", {}).get("attempts", 0) + 3
        time.sleep(0.05)
    phase("extreme_gaze", extreme_gaze)

    def sighup(st):
        if st.get("n", 0) < 10 and time.time() > st.get("next", 0):
            server.send_signal(signal.SIGHUP)
            st["n"] = st.get("n", 0) + 1
            st["next"] = time.time() + 0.3
            st["extra"] = {"sighups": st["n"]}
    phase("sighup", sighup)

    def hijack(st):
        # Stream hellos with guessed session ids and zero tokens on every region port.
        for k in range(6):
            try:
                s = connect(port + 1 + k)
                body = struct.pack("<QB", random.getrandbits(64), k) + bytes(32)
                s.sendall(frame(T_STREAM_HELLO, body))
                t, _ = read_frame(s)
                st.setdefault("extra", {"attempts": 0, "refused": 0})
                st["extra"]["attempts"] += 1
                st["extra"]["refused"] += t == T_ERROR
                s.close()
            except OSError:
                pass
    phase("stream_hijack", hijack)

    rss_before = rss_mb(server.pid)
    def flood(st):
        if "s" not in st:
            st["s"], _ = handshake(port, "flood", rcvbuf=4096)
            st["burst"] = b"".join(frame(T_PING, struct.pack("<q", i)) for i in range(2000))
            st["sent"], st["extra"] = 0, {}
        if st.get("cut"):
            return
        try:
            st["s"].settimeout(0.05)
            st["s"].sendall(st["burst"])
            st["sent"] += 2000
        except (socket.timeout, BlockingIOError):
            pass
        except OSError:
            st["cut"] = True
        st["extra"] = {"pings_sent": st["sent"], "disconnected": bool(st.get("cut")),
                       "rss_before_mb": round(rss_before, 1), "rss_after_mb": round(rss_mb(server.pid), 1)}
    phase("ping_flood_no_read", flood)

    def silent(st):
        st.setdefault("socks", [])
        if len(st["socks"]) < 3 * 4:
            try:
                s, _ = handshake(port, "silent")
                if s:
                    st["socks"].append(s)
            except OSError:
                pass
        st["extra"] = {"silent_sessions_opened": len(st["socks"])}
    phase("silent_slot_holders", silent)

    def exhaust(st):
        # Hold 400 connections (the server's descriptor limit is 256: EMFILE), release them at 60 %.
        st.setdefault("socks", [])
        release_at = st.setdefault("release_at", time.time() + args.phase_s * 0.6)
        if time.time() < release_at and len(st["socks"]) < 400:
            for _ in range(50):
                try:
                    st["socks"].append(connect(port))
                except OSError:
                    break
            st["extra"] = {"connections_held": len(st["socks"])}
        elif st["socks"]:
            for s in st["socks"]:
                s.close()
            st["socks"].clear()
    phase("descriptor_exhaustion", exhaust)
    # After the exhaustion: does a new operator get frames?
    if "descriptor_exhaustion" in results:
        probe = Legit(os.path.join(bindir, "operator_client"), port, os.path.join(tmp, "probe.jsonl"))
        t0 = time.time()
        first = None
        while time.time() - t0 < 5 and first is None:
            probe.poll()
            first = next((t for t, j in probe.lines if j["frames"] > 0), None)
            time.sleep(0.01)
        probe.stop()
        results["descriptor_exhaustion"]["new_operator_first_frame_s"] = round(first - t0, 2) if first else None

    phase("baseline_again", lambda st: None)
    if not wanted or "restart" in wanted:
        # kill -9 and restart; time from "serving" to the operator's first frame after it.
        server.kill()
        server.wait()
        for _ in range(200):
            legit.poll()  # every line of the old session read before the restart
            time.sleep(0.01)
        server, accepting = start_server()
        first = None
        while time.time() - accepting < 10 and first is None:
            legit.poll()
            first = next((t for t, j in legit.lines if t > accepting and j["frames"] > 0), None)
            time.sleep(0.005)
        results["restart"] = {"recovery_s": round(first - accepting, 2) if first else None, "resolution_s": 0.1}
        print(f"restart: first frame {results['restart']['recovery_s']} s after the server accepted "
              f"(stats lines every 0.1 s)", file=sys.stderr)
    legit.stop()
    server.send_signal(signal.SIGTERM)
    server.wait(timeout=10)
    server_log.seek(0)
    log = server_log.read()
    results["server_log"] = {k: log.count(k) for k in ("session failed", "does not read", "accept on the control port failed",
                                                        "max_eye_distance_m", "unknown session or bad stream token", "idle for")}
    print(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
