"""The Record page: the twin's or the arms' view, the live φ/r/θ plots, the keypoint wizard,
teleoperation keys and the recording panel."""
