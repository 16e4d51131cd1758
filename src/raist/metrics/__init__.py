"""raist.metrics: risk-identification and behaviour metrics, the Table I evaluator, intervals."""

from raist.metrics.behaviour import (
    BinaryStats,
    MeanAveragePrecision,
    MulticlassAccuracy,
    average_precision,
)
from raist.metrics.bootstrap import Bootstrap, ClipScores, percentile_interval
from raist.metrics.compare import compare_methods, describe_comparison, format_comparison
from raist.metrics.evaluate import (
    annotated_boxes,
    clip_stratum,
    evaluate_clips,
    evaluate_predictions,
    format_table,
    gt_box,
    gt_boxes,
    gt_pair_ids,
    gt_risk_ids,
)
from raist.metrics.risk import (
    IOU_THRESHOLDS,
    PRF,
    FalseAlarmRate,
    MAccResult,
    MeanAccuracy,
    PairF1,
    box_iou,
)

__all__ = [
    "IOU_THRESHOLDS",
    "PRF",
    "BinaryStats",
    "Bootstrap",
    "ClipScores",
    "FalseAlarmRate",
    "MAccResult",
    "MeanAccuracy",
    "MeanAveragePrecision",
    "MulticlassAccuracy",
    "PairF1",
    "average_precision",
    "box_iou",
    "annotated_boxes",
    "clip_stratum",
    "compare_methods",
    "describe_comparison",
    "evaluate_clips",
    "evaluate_predictions",
    "format_comparison",
    "format_table",
    "gt_box",
    "gt_boxes",
    "gt_pair_ids",
    "gt_risk_ids",
    "percentile_interval",
]
