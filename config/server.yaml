# remote_server configuration. Every key is optional; the values below are the defaults unless noted.
# Relative paths are resolved against this file's directory. Override any key on the command line
# with --set section.key=value (for example --set pipeline.profile=F3).
server:
  name: fovea-remote
  listen_address: 0.0.0.0
  port: 47800                      # control session; region stream k on port + 1 + k
  max_operators: 4
  max_regions: 6                   # region streams offered (F3 uses six, F0 and FREF one)
  auth_key_file: ""                # pre-shared key (chmod 600); empty = no authentication
  socket_send_buffer_bytes: 1048576
  notsent_lowat_bytes: 131072      # TCP_NOTSENT_LOWAT: keeps stale frames out of the kernel queue
  handshake_timeout_s: 5
  max_control_message_bytes: 65536
map:
  path: ""                         # static map (.pcd/.ply, metres), e.g. ../../shared/data/pcl/office1.pcd
pipeline:
  frame_rate_hz: 30                # per operator, upper bound
  profile: F2                      # default profile of a new operator
  profiles_dir: profiles           # F0..F3, FREF
  codec: ""                        # NAME[:key=value,...] for every region; empty = the profile's codec
  encode_threads: 2
  gaze_hit_radius_m: 0.005         # disc radius of static-map points for the Embree gaze ray cast
  stats_interval_s: 1
robot:
  enabled: true                    # drive the simulated Panda (1 kHz, datasheet limits)
  state_rate_hz: 100               # joint states to every operator
  watchdog_timeout_s: 0.1          # stop (ramped) when the pilot's commands stop this long
  max_command_age_s: 0.1           # drop older commands
  velocity_limit_fraction: 1.0     # clamp commands to this fraction of the joint velocity limits
logging:
  level: info                      # trace | debug | info | warn | error | critical | off
  file: ""                         # also log to this file
