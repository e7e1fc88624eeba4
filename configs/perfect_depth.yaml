# Perfect depth: the head camera's rendering without the structured-light sensor's noise
# (vhgrasp/perception/depth_noise.py; the noise is on by default). A scenario to layer over another,
# to tell the sensor's share of an effect from the rest:
#   vhgrasp run --scenario configs/demo.yaml --scenario configs/perfect_depth.yaml ...
#   vhgrasp evaluate --scenario configs/paper_kinds_evaluation.yaml --scenario configs/perfect_depth.yaml
station:
  camera:
    depth_noise:
      enabled: false
