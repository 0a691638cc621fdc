"""Evaluation against ground truth: east/north STD and RMSE with the horizontal combination of
paper eq. (14), ATE/RPE as evo computes them, improvement percentages and the paper's Tables 2
and 3 (Markdown, CSV, JSON), and plots."""
from givnav.evaluation.ate import AteResult, ate, rpe
from givnav.evaluation.metrics import enu_errors, horizontal_metrics, improvement_pct
from givnav.evaluation.report import SOLUTIONS, evaluate, group_summary, run_record, table_markdown, write_tables

__all__ = ["enu_errors", "horizontal_metrics", "improvement_pct", "ate", "rpe", "AteResult", "evaluate", "run_record",
           "group_summary", "table_markdown", "write_tables", "SOLUTIONS"]
