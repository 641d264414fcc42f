from __future__ import annotations

import os

import torch

# Deterministic and friendly to a 2-core machine: the tensors here are small, so one thread
# per process is fastest and avoids oversubscription (GFC_TEST_THREADS overrides).
torch.set_num_threads(int(os.environ.get("GFC_TEST_THREADS", "1")))
