"""S6, the grasp scorer: the GPIS feature grids (`features`, `feature_config`), the network
and its checkpoints (`scorer`, `scorer_names`), the training data at scale (`dataset`: scene
plans, shards, resume, workers) and training itself (`train`, `train_config`, `train_data`,
`train_metrics`)."""
