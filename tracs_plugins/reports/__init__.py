"""Reports: the paper's tables (and plots) from TraCS result files."""

from tracs_plugins.reports.table1 import (
    DEFAULT_METRICS,
    POINT_METRICS,
    Table1Error,
    load_results,
    write_table1,
)

__all__ = ["DEFAULT_METRICS", "POINT_METRICS", "Table1Error", "load_results", "write_table1"]
