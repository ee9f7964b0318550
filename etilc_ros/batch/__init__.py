"""Vectorized trials: one numpy pass advances a batch of B trials of the same arm and law.

A batch shares the arm, the sample grid, the reference and the law; each trial has its own
seed (initial states, disturbance phases) and may have its own numeric gains. Every array
carries the batch axis; nothing loops over trials inside a sample. The numbers are those of
`etilc_ros.experiment.OfflineExperiment` up to round-off, and so are each trial's clips, its
status and its reason: the controller's limits and the trial manager's rule apply per trial
(tests/test_batch.py).
"""

from etilc_ros.batch.errors import BatchError
from etilc_ros.batch.experiment import BATCH_LAWS, BatchExperiment, BatchIterationResult

__all__ = ["BATCH_LAWS", "BatchError", "BatchExperiment", "BatchIterationResult"]
