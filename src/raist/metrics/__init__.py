"""raist.metrics: risk-identification and behaviour metrics, and the Table I evaluator."""

from raist.metrics.behaviour import (
    BinaryStats,
    MeanAveragePrecision,
    MulticlassAccuracy,
    average_precision,
)
from raist.metrics.evaluate import (
    evaluate_clips,
    evaluate_predictions,
    format_table,
    gt_box,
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
    "FalseAlarmRate",
    "MAccResult",
    "MeanAccuracy",
    "MeanAveragePrecision",
    "MulticlassAccuracy",
    "PairF1",
    "average_precision",
    "box_iou",
    "evaluate_clips",
    "evaluate_predictions",
    "format_table",
    "gt_box",
    "gt_risk_ids",
]
