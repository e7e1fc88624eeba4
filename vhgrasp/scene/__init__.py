"""The objects on the table: the mesh library and the procedural shapes (`objects`), their
published masses (`masses`) and the rigid bodies the station simulates (`object_bodies`)."""
