# Fig. 3 with a stride-2 second convolution in place of the max-pool (the all-convolutional net,
# Springenberg et al. 2015): 32 -> 14 -> 6 on the 32^3 grid of 0.30 m, the same 32 x 6^3 features
# into the fusion FC 128, for an eighth of the second convolution's multiply-adds.
network:
  pose_hidden: [64, 64]
  conv1: [5, 2, 32]
  conv2: [3, 2, 32]
  pool: 1
  fusion_hidden: 128
feature_config:
  grid_size: 32
  side: 0.30
