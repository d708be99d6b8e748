"""Loop closure: candidates from the LiDAR (and the camera), verified by scan matching and ICP."""
