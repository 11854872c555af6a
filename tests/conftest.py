"""Shared test set-up."""

import os
import sys

import pytest
import torch as th

os.environ.setdefault("MPLBACKEND", "Agg")
# The zoo's scripts import their shared glue as siblings (they are run as `python zoo/<script>.py`).
sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "zoo"))


@pytest.fixture(autouse=True)
def one_torch_thread():
    """
    Tiny networks run fastest on one thread, and with two threads each they slow down many times over
    when the other pytest-xdist worker holds a core.
    """
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)
