"""Warm-start pilot: PE-MADDPG / MADDPG on urban_inspection_v1 from the ScriptedPlanner (one seed)."""
import json, sys, time, os
import numpy as np, torch as th
th.set_num_threads(1)
from stable_baselines3.common.callbacks import BaseCallback
from urban_uav import urban_inspection_v1, ScriptedPlanner
from sb3_pemaddpg import PEMADDPG, MADDPG
from sb3_pemaddpg.checkpoints import ResumableCheckpointCallback
from pemaddpg_zoo import episodes, runs

algo_name, seed, steps = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
algo = {"pemaddpg": PEMADDPG, "maddpg": MADDPG}[algo_name]
out = f"logs/warm/{algo_name}_seed{seed}"
os.makedirs(out, exist_ok=True)
env_fn = lambda: urban_inspection_v1.parallel_env(max_steps=1000)
env = env_fn()
curve = open(f"{out}/curve.csv", "w"); curve.write("steps,MCR,OAR,BVR,FKR\n")
def evaluate(model, seeds):
    records = episodes.play_episodes(model, env_fn, seeds)
    return episodes.aggregate(records), records
class Curve(BaseCallback):
    def _on_step(self):
        if self.num_timesteps % 5000 == 0:
            agg, _ = evaluate(self.model, runs.validation_seeds(20))
            curve.write(f"{self.num_timesteps},{agg.get('MCR')},{agg.get('OAR')},{agg.get('BVR')},{agg.get('FKR')}\n"); curve.flush()
            print("curve", self.num_timesteps, agg, flush=True)
        return True
model = algo(env, seed=seed, gamma=0.99, buffer_size=200_000, learning_rate=1e-4, critic_learning_rate=2e-4,
             batch_size=128, tau=0.005, device="cpu", verbose=1)
t0 = time.time()
model.warm_start(ScriptedPlanner(env), n_transitions=10_000, bc_steps=5_000, critic_warmup_steps=5_000, seed=seed)
print("warm start done", time.time() - t0, flush=True)
agg, _ = evaluate(model, runs.validation_seeds(20)); print("curve 0", agg, flush=True)
curve.write(f"0,{agg.get('MCR')},{agg.get('OAR')},{agg.get('BVR')},{agg.get('FKR')}\n"); curve.flush()
model.learn(steps, callback=[Curve(), ResumableCheckpointCallback(5000, f"{out}/checkpoints")], log_interval=10)
model.save(f"{out}/final_model")
agg, records = evaluate(model, runs.EVAL_SEEDS)
json.dump({"final_eval_100": agg, "records": records, "wall_s": time.time() - t0}, open(f"{out}/final.json", "w"), default=str)
print("final", agg, flush=True)
