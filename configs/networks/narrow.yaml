# Fig. 3 at half the channels: 16 filters in both convolutions, fusion FC 64, pose FC 32-32, on the same
# 32^3 grid of 0.30 m (a third of Fig. 3's multiply-adds: the second convolution's cost goes with
# filters in x filters out).
network:
  pose_hidden: [32, 32]
  conv1: [5, 2, 16]
  conv2: [3, 1, 16]
  pool: 2
  fusion_hidden: 64
feature_config:
  grid_size: 32
  side: 0.30
