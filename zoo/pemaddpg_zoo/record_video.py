"""``python -m pemaddpg_zoo.record_video``: rl_zoo3's ``record_video`` on a zoo run (see
:mod:`pemaddpg_zoo.rl_zoo3_tools`)."""

from pemaddpg_zoo.rl_zoo3_tools import run_rl_zoo3_module

if __name__ == "__main__":
    run_rl_zoo3_module("rl_zoo3.record_video")
