# The head camera with the structured-light sensor's depth noise (vhgrasp/depth_noise.py),
# a scenario to layer over another:
#   vhgrasp run --scenario configs/station_depth_noise.yaml ...
#   vhgrasp evaluate --scenario configs/paper_evaluation.yaml --scenario configs/station_depth_noise.yaml
station:
  camera:
    depth_noise:
      enabled: true
      seed: 0
