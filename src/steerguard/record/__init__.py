"""Run logs: the one log type, save and load."""

from .log import PLAN_COLUMNS, TRACE_COLUMNS, RunLog, write_atomic

__all__ = ["RunLog", "TRACE_COLUMNS", "PLAN_COLUMNS", "write_atomic"]
