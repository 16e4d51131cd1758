"""raist.risk: causal risk identification by intervention (paper Sec. IV)."""

from raist.risk.intervention import (
    GroupScore,
    RiskResult,
    identify_risk,
    removal_scores,
    removal_scores_looped,
)

__all__ = [
    "GroupScore",
    "RiskResult",
    "identify_risk",
    "removal_scores",
    "removal_scores_looped",
]
