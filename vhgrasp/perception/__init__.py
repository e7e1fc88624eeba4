"""What the robot knows of the object: S1, the head camera's cloud turned into an observed
surface (`surface`) with the sensor's depth noise (`depth_noise`); S2, where to touch next
(`exploration`); S3, the Gaussian Process Implicit Surface fused from sight and touch
(`gpis`)."""
