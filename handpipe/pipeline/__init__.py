"""The cached pipeline: ``handpipe run`` and what sweeps run per point."""

from handpipe.pipeline.run import DEFAULT_STAGES, RunResult, run_pipeline

__all__ = ["DEFAULT_STAGES", "RunResult", "run_pipeline"]
