# operator_client configuration. Every key is optional; the values below are the defaults.
# Relative paths are resolved against this file's directory. Override any key on the command line
# with --set section.key=value, or with the dedicated flags (--server, --gaze, --profile, ...).
operator:
  name: operator
  server: 127.0.0.1:47800          # HOST:PORT of the remote_server control port
  auth_key_file: ""                # the server's pre-shared key; empty = none
  gaze: scripted                   # scripted | trace:FILE | udp:PORT
  gaze_seed: 1
  profile: ""                      # requested profile; empty = the server's default
  duration_s: 0                    # 0 = until SIGINT/SIGTERM
stream:
  sync_deadline_ms: 50             # a frame waits at most this long for its late regions
  decode_threads: 2
  max_message_bytes: 67108864
  connect_timeout_s: 3
  reconnect_initial_s: 0.5         # backoff doubles up to reconnect_max_s
  reconnect_max_s: 5
  clock_ping_interval_s: 1
teleop:
  controller: ""                   # "" = no robot control | trace:FILE | udp:PORT (FVCT datagrams)
  targets: ""                      # CSV of task targets to score a scripted run (name,time_s,x_m,y_m,z_m)
  command_rate_hz: 100
  motion_scale: 1.0                # tool translation per controller translation
output:
  stats_out: ""                    # JSON lines, one per interval; the last one is the run's summary
  stats_interval_s: 1
  dump_pcd_dir: ""                 # write every dump_every-th frame as PCD here
  dump_every: 30
logging:
  level: info
  file: ""
