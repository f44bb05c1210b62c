# remote_server configuration. Every key is optional; the values below are the defaults unless said
# otherwise. Unknown keys are errors that name this file and the key.
source:
  # synthetic (built-in Embree scenes, the default) | frames (7-Scenes layout) | tum (TUM RGB-D
  # layout) | klg (ElasticFusion log) | openni2 (live device or .oni recording).
  # --source TYPE and --path P on the command line override these two.
  type: synthetic
  path: ""                 # dataset directory, .klg file, OpenNI2 URI or .oni file ("" = first device)
  rate_hz: 30              # frames per second: synthetic camera, `frames` timestamps, openni2 mode
  realtime: true           # hand frames out at their timestamps' pace (false: as fast as they come)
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
