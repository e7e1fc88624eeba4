# Fig. 3's layers on a 24^3 grid over the same 0.30 m (voxels of 12.5 mm instead of 9.4 mm;
# 24 -> 10 -> 8 -> 4): the features change (FeatureConfig.grid_size), so its data need no
# regeneration but its checkpoints take only 24^3 grids.
network:
  pose_hidden: [64, 64]
  conv1: [5, 2, 32]
  conv2: [3, 1, 32]
  pool: 2
  fusion_hidden: 128
feature_config:
  grid_size: 24
  side: 0.30
