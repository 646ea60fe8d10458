"""The core's reports as typed objects (frozen classes made in Rust, native/python/src/reports.rs):
each attribute is a field of the core's report, with its name and type (``_native.pyi`` lists
them; tests/test_stubs.py checks them against real reports). ``to_dict()`` gives plain data where
a caller writes a report out."""

from ._native import (BuildReport, DatasetInfo, EpochStats, ExportReport, JobReport, LinearComparison, Problem, RuntimeInfo,
                      ShapeResidual, Splits, StepLosses, SynthSummary, TrainReport)

__all__ = ["BuildReport", "DatasetInfo", "EpochStats", "ExportReport", "JobReport", "LinearComparison", "Problem",
           "RuntimeInfo", "ShapeResidual", "Splits", "StepLosses", "SynthSummary", "TrainReport"]
