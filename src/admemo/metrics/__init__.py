"""Evaluation metrics of App. B.1, registered by name and shared with the RL reward."""

from admemo.metrics.core import (METRIC_KEYS, METRICS, MetricsConfig, ade_per_rollout, aggregate, box_corners,
                                 compute_metrics, per_keyframe_metrics, register_metric)
from admemo.metrics.language import decode_success_rate, mcq_accuracy, mcq_correct
from admemo.metrics.stops import Stops, first_stop
from admemo.metrics.table import markdown_table

__all__ = ["METRIC_KEYS", "METRICS", "MetricsConfig", "ade_per_rollout", "aggregate", "box_corners",
           "compute_metrics", "per_keyframe_metrics", "register_metric", "decode_success_rate", "mcq_accuracy",
           "mcq_correct", "Stops", "first_stop", "markdown_table"]
