# The station with the head camera's structured-light depth noise (vhgrasp/depth_noise.py):
#   vhgrasp run --config configs/station_depth_noise.yaml ...
#   vhgrasp evaluate --config configs/station_depth_noise.yaml ...
camera:
  depth_noise:
    enabled: true
    seed: 0
