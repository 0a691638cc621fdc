"""Evaluation against ground truth: east/north STD and RMSE with the horizontal combination of
paper eq. (14), and improvement percentages in the layout of the paper's Tables 2 and 3."""
from givnav.evaluation.metrics import enu_errors, horizontal_metrics, improvement_pct

__all__ = ["enu_errors", "horizontal_metrics", "improvement_pct"]
