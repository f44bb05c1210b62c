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
  max_frames: 0                    # exit after this many frames (0 = no limit); --frames N
stream:
  sync_deadline_ms: 50             # a frame waits at most this long for its late regions
  decode_threads: 2
  max_message_bytes: 67108864
  connect_timeout_s: 3
  reconnect_initial_s: 0.25        # backoff doubles up to reconnect_max_s
  reconnect_max_s: 0.5             # short: frames resume within a second of a server restart
  clock_ping_interval_s: 1
  dispersion_feedback: true        # rate feedback carries the frames' arrival rate (docs/RATE.md)
teleop:
  controller: ""                   # "" = no robot control | trace:FILE | udp:PORT (FVCT datagrams)
  targets: ""                      # CSV of task targets to score a scripted run (name,time_s,x_m,y_m,z_m)
  command_rate_hz: 100
  motion_scale: 1.0                # tool translation per controller translation
output:
  stats_out: ""                    # JSON lines, one per interval; the last one is the run's summary
  stats_interval_s: 1
  progress_interval_s: 5           # one human line (fps, m2p, MB/s, complete, robot) at info level; 0 = none
  dump_pcd_dir: ""                 # write every dump_every-th frame as PCD (or PLY) here
  dump_every: 30
  dump_format: pcd                 # pcd (XYZRGB) | ply (XYZRGB + region index), map frame O, metres
handoff:                           # rendering handoff for a game engine (docs/HANDOFF.md)
  target: ""                       # "" = off | shm:NAME (POSIX shared memory /NAME)
  texture_width: 1024              # texels per row of the RGBA32F positions / RGBA8 colours
  max_points: 524288               # capacity per frame; texture height = ceil(max_points / width)
  min_splat_size_cm: 0.5           # splat size (w) of unsampled regions (fovea, FREF)
viewer:                            # desktop window (--viewer) and offscreen snapshots (--snapshot)
  enabled: false
  width_px: 1280
  height_px: 720
  fov_y_deg: 60
  eye_m: [0, 0, 0]                 # camera in the map frame O; the default is the Kinect's own view
  target_m: [0, 0, 1]              # of a PCL cloud (y down, z forward), as office1.pcd; for a y-up
  up: [0, -1, 0]                   # map looking along -z use target_m: [0, 0, -1], up: [0, 1, 0]
  gaze_point: [0.5, 0.5]           # gaze "viewer" without a mouse (snapshots): fraction of width, height
  color_regions: false             # colour points by region (key R)
  show_robot: true                 # robot from its joint states (key B)
  show_gaze: true                  # gaze marker in the window (key G)
  splat_scale: 1.4                 # splat edge = scale x region voxel size (overlap closes gaps)
  min_splat_px: 2                  # splat size bounds on screen
  max_splat_px: 64
  snapshot: ""                     # PNG of the operator's view of the last frame, written at exit
  snapshot_regions: false          # the snapshot with regions coloured
foxglove:                          # Foxglove WebSocket bridge + live web view (README, "Watching the stream")
  port: 0                          # 0 = off | PORT: ws://ADDRESS:PORT, subprotocol foxglove.websocket.v1; --foxglove PORT
  address: 127.0.0.1               # no authentication: loopback unless you mean it
  web_port: 0                      # 0 = off | PORT: http://ADDRESS:PORT/ (needs port); --web PORT
  web_root: ""                     # the page's files; "" = installed <bin>/../share/fovea/web, else the build/source tree
  max_clients: 16                  # connections beyond this are refused
  write_timeout_s: 30              # a client that reads nothing for this long is dropped
tls:                               # TLS 1.3, mutual authentication, on every socket (docs/SECURITY.md)
  ca_file: ""                      # the site CA (PEM); empty = TLS off. Installed: /etc/fovea/tls/ca.pem
  cert_file: ""                    # this operator's certificate, e.g. /etc/fovea/tls/operator.pem
  key_file: ""                     # its key (mode 600, owned by fovea), e.g. /etc/fovea/tls/operator.key
  server_name: ""                  # name or IP in the server's certificate; "" = the host of operator.server
logging:
  level: info
  file: ""
