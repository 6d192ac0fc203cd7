"""Visualisation: Rerun recordings of trials (entity paths, timelines, default blueprint)."""

from .rerun import NullRecorder, RerunRecorder, RerunSink, default_blueprint, parse_rerun_arg

__all__ = ["NullRecorder", "RerunRecorder", "RerunSink", "default_blueprint", "parse_rerun_arg"]
