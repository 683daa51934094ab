"""What a pool's fork server loads once, so that each worker process forks with it loaded.

A worker spawned fresh spent about 5 s of CPU importing torch, stable-baselines3 and the
environments, and building its first optimizer (torch imports ``torch._dynamo`` on the first
``Optimizer``): per worker, per run. The local executor's processes fork from one server
that has done this once (``LocalExecutor``); nothing here trains or starts a thread.
"""

from __future__ import annotations

import importlib
import os

os.environ["OMP_NUM_THREADS"] = "1"  # before torch is imported: the workers' one thread each

import torch

# every built-in family, both trainers and the evaluation
for name in ("engine.envs", "engine.training.sb3", "engine.training.batched", "engine.training.evaluation"):
    importlib.import_module(name)
torch.set_num_threads(1)
torch.optim.Adam([torch.nn.Parameter(torch.zeros(1))])  # the first optimizer's one-off import
