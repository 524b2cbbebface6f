"""Skeleton tracking from RGB-D: MoveNet keypoints lifted with depth, smoothed, tracked."""

from edge_app.pose.errors import PoseError, PoseInputError, PoseModelError
from edge_app.pose.estimator import COCO17, Person2D, PoseEstimator2D
from edge_app.pose.interface import Tracker
from edge_app.pose.lifting import LiftOptions, lift
from edge_app.pose.one_euro import OneEuroFilter
from edge_app.pose.tracker import SkeletonTracker, StillOptions, TrackId

__all__ = ["COCO17", "LiftOptions", "OneEuroFilter", "Person2D", "PoseError", "PoseEstimator2D",
           "PoseInputError", "PoseModelError", "SkeletonTracker", "StillOptions", "TrackId",
           "Tracker", "lift"]
