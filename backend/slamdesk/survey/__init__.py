"""Survey accuracy: targets (anchored to the map), spans against reference distances, and the
accuracy report."""

from .report import (ReportInputs, ReportTarget, build_report, draw_targets, report_csv, report_html,
                     report_pdf)
from .spans import (DEFAULT_TOLERANCE, SpanResult, StretchPath, measure, read_references_csv, stretches_across,
                    summarise)
from .targets import Anchor, SurveyedTarget, anchor_point, locate, passes_near, read_targets_csv

__all__ = ["Anchor", "DEFAULT_TOLERANCE", "ReportInputs", "ReportTarget", "SpanResult", "StretchPath", "SurveyedTarget",
           "anchor_point", "build_report", "draw_targets", "locate", "measure", "passes_near", "read_references_csv",
           "read_targets_csv", "report_csv", "stretches_across", "report_html", "report_pdf", "summarise"]
