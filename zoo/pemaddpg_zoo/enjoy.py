"""``python -m pemaddpg_zoo.enjoy``: rl_zoo3's ``enjoy`` on a zoo run, with its flags (see
:mod:`pemaddpg_zoo.rl_zoo3_tools`)."""

from pemaddpg_zoo.rl_zoo3_tools import run_rl_zoo3_module

if __name__ == "__main__":
    run_rl_zoo3_module("rl_zoo3.enjoy")
