"""raist.risk: causal risk identification by intervention (paper Sec. IV), and baselines."""

from raist.risk.intervention import identify_risk, removal_scores, removal_scores_looped
from raist.risk.predictions import RiskGroup, RiskPrediction, read_predictions, write_predictions

__all__ = [
    "RiskGroup",
    "RiskPrediction",
    "identify_risk",
    "read_predictions",
    "removal_scores",
    "removal_scores_looped",
    "write_predictions",
]
