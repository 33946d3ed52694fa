"""Evaluation metrics of App. B.1, registered by name and shared with the RL reward."""

from admemo.geometry.stops import StopRule, Stops, first_stop
from admemo.metrics.core import (METRIC_KEYS, METRICS, MetricsConfig, ade_per_rollout, aggregate,
                                 compute_metrics, per_keyframe_metrics, register_metric)
from admemo.metrics.language import decode_success_rate, mcq_accuracy, mcq_correct
from admemo.metrics.table import markdown_table

__all__ = ["METRIC_KEYS", "METRICS", "MetricsConfig", "ade_per_rollout", "aggregate",
           "compute_metrics", "per_keyframe_metrics", "register_metric", "decode_success_rate", "mcq_accuracy",
           "mcq_correct", "StopRule", "Stops", "first_stop", "markdown_table"]
