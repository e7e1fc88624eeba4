# The paper's Fig. 3 network, the shipped models/scorer/scorer.pt and TrainConfig's default: on a 32^3 grid
# of 0.30 m, conv(5, 2, 32) -> conv(3, 1, 32) -> max-pool 2 (32 -> 14 -> 12 -> 6), pose FC 64-64, fusion FC 128.
# Training settings (`vhgrasp train --config configs/networks/fig3.yaml`); the other fields keep their defaults.
network:
  pose_hidden: [64, 64]
  conv1: [5, 2, 32]
  conv2: [3, 1, 32]
  pool: 2
  fusion_hidden: 128
feature_config:
  grid_size: 32
  side: 0.30
