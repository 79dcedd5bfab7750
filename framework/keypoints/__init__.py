"""2-D keypoint detections: the layouts detectors write, the files they write them in, and
the choice of one person followed through the frames."""
