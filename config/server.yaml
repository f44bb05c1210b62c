# remote_server configuration. Every key is optional; the values below are the defaults unless noted.
# Relative paths are resolved against this file's directory. Override any key on the command line
# with --set section.key=value (for example --set pipeline.profile=F3).
server:
  name: fovea-remote
  # Safe by default: without tls.* or auth_key_file only this machine (loopback) may connect. Another
  # address (0.0.0.0 = every interface) needs tls.* (certificates) or auth_key_file, or
  # allow_unauthenticated_remote: true (warned).
  listen_address: 127.0.0.1
  port: 47800                      # control session; region stream k on port + 1 + k
  max_operators: 4
  max_regions: 6                   # region streams offered (F3 uses six, F0 and FREF one)
  auth_key_file: ""                # pre-shared key (chmod 600); empty = no authentication
  allow_unauthenticated_remote: false  # true: listen beyond loopback with no authentication
  socket_send_buffer_bytes: 1048576
  notsent_lowat_bytes: 131072      # TCP_NOTSENT_LOWAT: keeps stale frames out of the kernel queue
  tcp_congestion: ""               # TCP congestion control of every stream, e.g. reno; "" = the system's default (docs/RATE.md)
  handshake_timeout_s: 5
  max_control_message_bytes: 65536
  idle_timeout_s: 10               # a control session that sends nothing this long is closed
  max_eye_distance_m: 1000         # gaze samples with the head farther than this from the map are refused
tls:                               # TLS 1.3, mutual authentication, on every socket (docs/SECURITY.md)
  ca_file: ""                      # the site CA (PEM); empty = TLS off. Installed: /etc/fovea/tls/ca.pem
  cert_file: ""                    # the server's certificate, e.g. /etc/fovea/tls/server.pem
  key_file: ""                     # its key (mode 600, owned by fovea), e.g. /etc/fovea/tls/server.key
  allowed_operators: []            # operator certificates accepted by CN or DNS SAN, e.g. [operator]; ["*"] = any the CA signed
map:
  path: ""                         # static map (.pcd/.ply, metres), e.g. ../../shared/data/pcl/office1.pcd
pipeline:
  frame_rate_hz: 30                # per operator, upper bound
  profile: F2                      # default profile of a new operator
  profiles_dir: profiles           # F0..F3, FREF
  codec: ""                        # NAME[:key=value,...] for every region; empty = the profile's codec
  sampling: exact                  # exact (the paper's, whole map per frame) | lod (multi-resolution map, static and live maps; docs/LOD.md)
  encode_threads: 2
  part_cache_mb: 0                 # lod: MB of a fovea's map nodes encoded once for every frame and operator that sends them (docs/LOD.md "Parts"); 0 = off.
                                   #   64 for many operators looking at the same place: less server CPU, 3 % more bytes; one operator's m2p p50 rose 2-11 ms with it
  part_min_points: 1024            # lod: the smallest such node sent as a part (fewer: more of the fovea cached, more pieces)
  gaze_hit_radius_m: 0.005         # disc radius of static-map points for the Embree gaze ray cast
  stats_interval_s: 1
  progress_interval_s: 5           # one human line (operators, fps, MB/s, map) at info level; 0 = none
stream:
  # auto: each operator's quality level (coarser sampled regions, fewer colour bits, outer regions
  # less often; the fovea never changes) follows what its path delivers, and regions the operator
  # already holds are not resent (docs/RATE.md), so the server's CPU follows the eye: choose it
  # for many operators or large maps (README "Multi-resolution map"); off: every region of the
  # profile every frame, as the paper's method sends them.
  rate_control: off
  max_rate_MBps: 125               # per operator, never exceeded with rate_control auto
  pacing_backlog: false            # true: unsent bytes with the RTT at its minimum are the sender's pacing, not congestion (docs/RATE.md)
  rate_probe: false                # step the level up while the RTT stays at its minimum and frames arrive whole (docs/RATE.md)
  capacity_probe: true             # time padding trains on the probe stream and jump to the level they show fits (docs/RATE.md)
robot:
  enabled: true                    # drive the simulated Panda (1 kHz, datasheet limits)
  state_rate_hz: 100               # joint states to every operator
  watchdog_timeout_s: 0.1          # stop (ramped) when the pilot's commands stop this long
  max_command_age_s: 0.1           # drop older commands
  max_command_lead_s: 0.05         # drop commands stamped further in the future (clock fault)
  velocity_limit_fraction: 1.0     # clamp commands to this fraction of the joint velocity limits
logging:
  level: info                      # trace | debug | info | warn | error | critical | off
  file: ""                         # also log to this file
source:
  # synthetic (built-in Embree scenes, the default) | frames (7-Scenes layout) | tum (TUM RGB-D
  # layout) | klg (ElasticFusion log) | openni2 (live device or .oni recording).
  # --source TYPE and --path P on the command line override these two.
  type: synthetic
  path: ""                 # dataset directory, .klg file, OpenNI2 URI or .oni file ("" = first device)
  rate_hz: 30              # frames per second: synthetic camera, `frames` timestamps, openni2 mode
  realtime: true           # hand frames out at their timestamps' pace (false: as fast as they come); the live map takes the newest due, counting the rest as skipped
  loop: false              # start again at the end (timestamps keep increasing)
  depth_scale: 0           # raw depth units per metre; 0 = format default (frames/klg 1000, tum 5000)
  dataset_up_axis: "y"     # dataset world axis that points up: y, -y (KinectFusion/7-Scenes style), z
  width: 640               # pixels: synthetic renderer, openni2 mode, klg logs (which do not store it)
  height: 480
  skip_bad_frames: false   # true: log a bad frame (unreadable image, bad pose, ...) and go on
  tum_max_time_difference_s: 0.02   # colour/depth association tolerance of the tum reader
  decode_threads: 2        # frames/tum: threads decoding images ahead (1 = on the caller's thread)
  # intrinsics:            # replaces the source's own values, field by field (pixels)
  #   fx: 525
  #   fy: 525
  #   cx: 319.5
  #   cy: 239.5
  #   k1: 0
  #   k2: 0
  #   p1: 0
  #   p2: 0
  synthetic:
    scene: living_room     # living_room | office | balloon (a room with moving balloons)
    seed: 1                # same seed, same frames
    noise: true            # Kinect-like depth noise, disparity quantization, dropouts; colour noise
    frames: 0              # sequence length, 0 = unbounded
    threads: 2             # render threads (results do not depend on it)
    trajectory_period_s: 30   # the camera path is closed and repeats with this period
fusion:
  # Live surfel map (ElasticFusion-style, CPU) used when map.path is empty: the source above is fused
  # into a map that is streamed as it grows.
  track: gt                # camera pose: gt (the source's ground truth) | icp (frame-to-model tracking)
  on_loss: relocalize      # icp tracking lost: relocalize (do not fuse, retry from the last good pose) | reset (new map)
  max_surfels: 2000000     # memory cap; least recently updated surfels are evicted first
  threads: 2               # per-pixel worker threads
  min_depth_m: 0.3         # measurements outside [min, max] are ignored
  max_depth_m: 3.5
  association_distance_m: 0.01   # along the normal, times (1 + z²)
  association_normal_deg: 30
  normal_radius_px: 2      # normals from neighbours this many pixels away
  max_radius_m: 0.05       # surfel radius cap
  confidence_threshold: 10 # stable surfels (streamed, ray cast, exported) have at least this weight
  unstable_window_s: 1     # unstable surfels not updated for this long are removed
  merge_distance_factor: 0.5     # merge neighbours closer than this times the smaller radius
  merge_normal_deg: 15
  free_space_margin_m: 0.05      # seen through by more than this times (1 + z): free-space violation
  free_space_penalty: 2          # confidence a stable surfel loses per violation
  depth_edge_jump_m: 0.05        # no normal across depth steps above this times (1 + z)
