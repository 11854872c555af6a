"""Tables and figures of the formation diagnosis from play_mixed.py's data (issue 31, diagnosis (1)-(3)).

    python results/formation_v3/scripts/analyze.py

Writes results/formation_v3/{t1_conditions,t2_follower_terms,t2_counterfactual,t2_risk_vs_error,
t2_return_scale,t2_follower_travel,t2_noise_risk,t3_response,t3_gap}.csv and fig_conditions.png, fig_risk_response.png; prints every table as markdown.
"""

from __future__ import annotations

import csv
import subprocess
from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch as th  # noqa: E402

from urban_uav.rewards import TERM_NAMES  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "data"
TAGS = [
    ("planner_all", "planner", "planner leader + planner followers (d)"),
    ("pemaddpg_learned_all", "PE-MADDPG", "learned leader + learned followers (c)"),
    ("pemaddpg_lead_learned", "PE-MADDPG", "learned leader + planner followers (a)"),
    ("pemaddpg_lead_planner", "PE-MADDPG", "planner leader + learned followers (b)"),
    ("maddpg_learned_all", "MADDPG", "learned leader + learned followers (c)"),
    ("maddpg_lead_learned", "MADDPG", "learned leader + planner followers (a)"),
    ("maddpg_lead_planner", "MADDPG", "planner leader + learned followers (b)"),
]
GAMMA = 0.99
D_SAFE = 30.0
TRAIL = 50.0  # m: a follower this close (horizontally) to a point the leader already passed trails it
FOLLOWERS = ("follower_0", "follower_1")


def load(tag: str):
    eps = list(csv.DictReader(open(DATA / f"{tag}.episodes.csv")))
    z = dict(np.load(DATA / f"{tag}.steps.npz"))
    return eps, z


def followers_learned(tag: str) -> bool:
    return tag.endswith("learned_all") or tag.endswith("lead_planner")


def md(rows: list[dict], cols: list[str]) -> str:
    def f(v):
        return f"{v:.3g}" if isinstance(v, float) and abs(v) < 0.01 and v != 0 else (
            f"{v:.2f}" if isinstance(v, float) else str(v))  # fmt: skip

    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    out += ["| " + " | ".join(f(r[c]) for c in cols) + " |" for r in rows]
    return "\n".join(out)


def write(name: str, rows: list[dict]) -> None:
    with open(ROOT / f"{name}.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def trailing(z) -> np.ndarray:
    """(T, F) bool: the follower is within TRAIL m (horizontally) of a point the leader passed earlier this episode."""
    pos, ep = z["pos"], z["episode"]
    out = np.zeros((len(ep), pos.shape[1] - 1), dtype=bool)
    for e in np.unique(ep):
        idx = np.flatnonzero(ep == e)
        lead = pos[idx, 0, :2]
        for i in range(1, pos.shape[1]):
            gap = np.linalg.norm(pos[idx, i, None, :2] - lead[None], axis=2)  # (t, s)
            gap[np.triu_indices_from(gap, k=1)] = np.inf
            out[idx, i - 1] = gap.min(axis=1) < TRAIL
    return out


def end_step_mask(eps, z, agent_index: int) -> np.ndarray:
    """(T,) bool: the last step of an episode that this agent's collision or airspace exit ended."""
    ep = z["episode"]
    last = np.r_[ep[1:] != ep[:-1], True]
    name = ("leader", *FOLLOWERS)[agent_index]
    failed = np.array([name in e["end_agents"].split() for e in eps])
    return last & failed[ep]


def table1(data) -> list[dict]:
    rows = []
    for tag, algo, cond in TAGS:
        eps, z = data[tag]
        d, dform = z["dist"], float(z["d_form"])
        err = (d - dform) / dform
        ends = Counter((e["end_detail"] or e["end_cause"]) for e in eps)
        who = Counter(a for e in eps for a in e["end_agents"].split())
        succ = [float(e["FT"]) for e in eps if float(e["MCR"]) > 0.5]
        first_exit, early_speed = [], []  # every episode starts in formation: when does each follower leave it?
        for e in np.unique(z["episode"]):
            m = z["episode"] == e
            out = np.abs(d[m] - dform) > 0.1 * dform
            for i in range(out.shape[1]):
                k = np.flatnonzero(out[:, i])
                first_exit.append(k[0] + 1 if len(k) else m.sum())
            early_speed.append(z["act_flown"][m][:20, 1:, 0].mean())
        rows.append(dict(
            policy=algo, condition=cond,
            MCR=100 * np.mean([float(e["MCR"]) for e in eps]), OAR=100 * np.mean([float(e["OAR"]) for e in eps]),
            FKR=100 * np.mean([float(e["FKR"]) for e in eps]), FKR_std=100 * np.std([float(e["FKR"]) for e in eps]),
            FT_success=float(np.mean(succ)) if succ else float("nan"),
            leader_speed=float(z["speed"][:, 0].mean()), follower_speed=float(z["speed"][:, 1:].mean()),
            in_tol=100 * float((np.abs(err) <= 0.1).mean()), too_far=100 * float((err > 0.1).mean()),
            too_close=100 * float((err < -0.1).mean()), beyond_2dform=100 * float((err > 1.0).mean()),
            median_abs_err=100 * float(np.median(np.abs(err))),
            first_exit_median=float(np.median(first_exit)), follower_speed_action_first20=float(np.mean(early_speed)),
            ends=", ".join(f"{k} {v}" for k, v in ends.most_common()),
            failed=", ".join(f"{k} {v}" for k, v in sorted(who.items())) or "-",
        ))  # fmt: skip
    return rows


def discounted_sums(z, agent_cols) -> np.ndarray:
    """(episodes, terms) mean over the given agents of each term's return from t = 0 at GAMMA."""
    ep, t, terms = z["episode"], z["t"], z["terms"]  # terms (T, N, 9)
    disc = GAMMA ** (t - 1)
    per = terms[:, agent_cols, :].mean(axis=1) * disc[:, None]
    return np.array([per[ep == e].sum(axis=0) for e in np.unique(ep)])


def table2(data) -> tuple[list[dict], list[dict]]:
    rows = []
    for tag, algo, cond in TAGS:
        eps, z = data[tag]
        terms = z["terms"][:, 1:, :]  # followers
        per_step = terms.reshape(-1, len(TERM_NAMES)).mean(axis=0)
        ep = z["episode"]
        undiscounted = np.array([terms[ep == e].sum(axis=0).mean(axis=0) for e in np.unique(ep)]).mean(axis=0)
        disc = discounted_sums(z, [1, 2]).mean(axis=0)
        r = dict(policy=algo, condition=cond)
        for k, name in enumerate(TERM_NAMES):
            if name in ("target",):
                continue
            r[f"{name}/step"] = float(per_step[k])
        for k, name in enumerate(TERM_NAMES):
            if name in ("formation", "velocity", "obstacle", "team", "success", "failure"):
                r[f"{name} sum"] = float(undiscounted[k])
        for k, name in enumerate(TERM_NAMES):
            if name in ("formation", "velocity", "obstacle", "team", "success", "failure"):
                r[f"{name} G0.99"] = float(disc[k])
        r["follower return G0.99"] = float(disc.sum())
        rows.append(r)
    # Counterfactual: with the same learned leader, the followers' return by term under the learned law (c)
    # and under the planner's law (a): what flying the formation would have paid the followers.
    cf = []
    for algo in ("pemaddpg", "maddpg"):
        for cond, label in (("learned_all", "learned followers (c)"), ("lead_learned", "planner followers (a)")):
            eps, z = data[f"{algo}_{cond}"]
            disc = discounted_sums(z, [1, 2]).mean(axis=0)
            fk = 100 * np.mean([float(e["FKR"]) for e in eps])
            cf.append(dict(policy=algo, followers=label, FKR=fk, MCR=100 * np.mean([float(e["MCR"]) for e in eps]),
                           formation=float(disc[4]), velocity=float(disc[5]), obstacle=float(disc[2]),
                           boundary=float(disc[1]), team=float(disc[6]), success=float(disc[7]),
                           failure=float(disc[8]), total=float(disc.sum())))  # fmt: skip
    return rows, cf


def table2_risk(data) -> tuple[list[dict], dict]:
    bins = [(-np.inf, -0.1, "too close (< -10 %)"), (-0.1, 0.1, "in tolerance"), (0.1, 0.5, "+10..50 %"),
            (0.5, 1.0, "+50..100 %"), (1.0, np.inf, "> +100 % (beyond 2 d_form)")]  # fmt: skip
    rows, curves = [], {}
    for who, tags in (("learned followers", [t for t, _, _ in TAGS if followers_learned(t)]),
                      ("planner followers", [t for t, _, _ in TAGS if not followers_learned(t)])):  # fmt: skip
        E, NEAR, COLL, TR, NEAR10 = [], [], [], [], []
        for tag in tags:
            eps, z = data[tag]
            err = (z["dist"] - float(z["d_form"])) / float(z["d_form"])
            tr = trailing(z)
            for i in (1, 2):
                E.append(err[:, i - 1])
                NEAR.append(z["building"][:, i] < D_SAFE)
                NEAR10.append(z["building"][:, i] < 10.0)
                COLL.append(end_step_mask(eps, z, i))
                TR.append(tr[:, i - 1])
        E, NEAR, COLL, TR, NEAR10 = map(np.concatenate, (E, NEAR, COLL, TR, NEAR10))
        curves[who] = (E, NEAR, COLL, TR)
        for lo, hi, label in bins:
            m = (E >= lo) & (E < hi) if hi != 0.1 else (E >= lo) & (E <= hi)
            rows.append(dict(followers=who, formation_error=label, follower_steps=int(m.sum()),
                             share_of_steps=100 * m.mean(), near_building_30m=100 * NEAR[m].mean(),
                             near_building_10m=100 * NEAR10[m].mean(),
                             failures_per_1000_steps=1000 * COLL[m].mean(), failures=int(COLL[m].sum()),
                             trailing_leader_path=100 * TR[m].mean()))  # fmt: skip
        for tr_flag, label in ((True, "trailing the leader's path"), (False, "off the leader's path")):
            m = (E > 0.1) & (TR == tr_flag)
            rows.append(dict(followers=who, formation_error=f"too far, {label}", follower_steps=int(m.sum()),
                             share_of_steps=100 * m.mean(), near_building_30m=100 * NEAR[m].mean(),
                             near_building_10m=100 * NEAR10[m].mean(),
                             failures_per_1000_steps=1000 * COLL[m].mean(), failures=int(COLL[m].sum()),
                             trailing_leader_path=100.0 * tr_flag))  # fmt: skip
    return rows, curves


def table2_noise(data_noise) -> list[dict]:
    """Followers flown with exploration noise on their actions: does following cost the followers crashes?"""
    rows = []
    for tag, z_eps in data_noise.items():
        eps, z = z_eps
        err = (z["dist"] - float(z["d_form"])) / float(z["d_form"])
        fol_fail = sum(a.startswith("follower") for e in eps for a in e["end_agents"].split())
        lead_fail = sum(a == "leader" for e in eps for a in e["end_agents"].split())
        rows.append(dict(run=tag, MCR=100 * np.mean([float(e["MCR"]) for e in eps]),
                         FKR=100 * np.mean([float(e["FKR"]) for e in eps]), in_tol=100 * float((np.abs(err) <= 0.1).mean()),
                         follower_speed=float(z["speed"][:, 1:].mean()),
                         follower_near_building_30m=100 * float((z["building"][:, 1:] < D_SAFE).mean()),
                         follower_failures=fol_fail, follower_failures_per_100_follower_episodes=100 * fol_fail / (2 * len(eps)),
                         leader_failures=lead_fail))  # fmt: skip
    return rows


def return_to_go(z, gamma: float = GAMMA) -> np.ndarray:
    """(T, N, terms) discounted return-to-go of every term from each step to the episode's end."""
    ep, terms = z["episode"], z["terms"]
    out = np.zeros_like(terms)
    acc = np.zeros(terms.shape[1:])
    for k in range(len(ep) - 1, -1, -1):
        if k == len(ep) - 1 or ep[k + 1] != ep[k]:
            acc = np.zeros(terms.shape[1:])
        acc = terms[k] + gamma * acc
        out[k] = acc
    return out


def table2_scale(data) -> list[dict]:
    """Scale of the follower's own terms against the shared ones in its critic's target: the spread (std over
    follower-steps) of each group's discounted return-to-go, and the own terms' gain from following."""
    own = [TERM_NAMES.index(k) for k in ("formation", "velocity", "obstacle", "boundary")]
    shared = [TERM_NAMES.index(k) for k in ("time", "team", "success", "failure")]
    rows = []
    for tag, algo, cond in TAGS:
        _, z = data[tag]
        g = return_to_go(z)[:, 1:, :]  # followers
        go, gs, gf = g[..., own].sum(-1).ravel(), g[..., shared].sum(-1).ravel(), g[..., 4].ravel()
        rows.append(dict(policy=algo, condition=cond, own_mean=float(go.mean()), own_std=float(go.std()),
                         formation_mean=float(gf.mean()), formation_std=float(gf.std()),
                         shared_mean=float(gs.mean()), shared_std=float(gs.std()),
                         share_of_variance_own=float(go.var() / (go.var() + gs.var()))))  # fmt: skip
    return rows


def follower_travel(data) -> list[dict]:
    """How far the followers fly: path length against the leader's, and the share of their steps inside the
    building-free start zone (start_keepout = d_form + 2 d_safe = 360 m around the leader's start)."""
    rows = []
    for tag, algo, cond in TAGS:
        _, z = data[tag]
        pos, ep = z["pos"].astype(float), z["episode"]
        path, inside = [], []
        for e in np.unique(ep):
            p = pos[ep == e]
            steps = np.linalg.norm(np.diff(p, axis=0), axis=2).sum(axis=0)  # (N,)
            path.append(steps[1:].mean() / max(steps[0], 1e-9))
            inside.append((np.linalg.norm(p[:, 1:, :2] - p[0, 0, :2], axis=2) < 360.0).mean())
        rows.append(dict(policy=algo, condition=cond, follower_path_over_leader_path=float(np.mean(path)),
                         follower_steps_in_start_zone=100 * float(np.mean(inside))))  # fmt: skip
    return rows


def expand(u: np.ndarray, length: float = 100.0) -> np.ndarray:
    """Squashed relative vectors (..., 3) back to metres (ObservationLayout.expand_relative)."""
    n = np.linalg.norm(u, axis=-1, keepdims=True)
    return u * (length / np.maximum(1.0 - n, 1e-9))


def table3(data) -> tuple[list[dict], list[dict], dict]:
    """Response of the followers' speed action to the observed slot error, and the too-far gap against noise."""
    edges = np.array([-300, -150, -60, -30, 0, 30, 60, 150, 300, 600])
    resp, gap, curves = [], [], {}
    for tag, algo, cond in TAGS:
        if not tag.endswith("learned_all") and tag != "planner_all":
            continue
        eps, z = data[tag]
        slot = expand(z["obs_ref"][:, 1:, 4:7].astype(float))  # follower frame, metres: x forward
        x = slot[..., 0].ravel()
        src = "act_planner" if tag == "planner_all" else "act_learned"
        a = z[src][:, 1:, 0].ravel()
        ap = z["act_planner"][:, 1:, 0].ravel()
        idx = np.digitize(x, edges)
        row = dict(policy=algo)
        means, pmeans = [], []
        for k in range(1, len(edges)):
            m = idx == k
            means.append(a[m].mean() if m.any() else np.nan)
            pmeans.append(ap[m].mean() if m.any() else np.nan)
            row[f"{edges[k - 1]}..{edges[k]}"] = float(means[-1])
        near = np.abs(x) < 150
        row["slope per 100 m (|x| < 150)"] = float(100 * np.polyfit(x[near], a[near], 1)[0])
        row["planner's on these obs"] = float(100 * np.polyfit(x[near], ap[near], 1)[0])
        resp.append(row)
        curves[algo] = (edges, np.array(means), np.array(pmeans))
        # Too-far steps: gap, speeds, actions, the sustained action offset that would close the gap in 100 steps.
        err = z["dist"] - float(z["d_form"])
        far = err > 0.1 * float(z["d_form"])
        v_l = np.repeat(z["speed"][:, :1], 2, axis=1)
        need = np.clip((v_l + err / 50.0) / 9.0 - 1.0, -1, 1)  # speed command closing the gap in 50 s
        a_f = z[src][:, 1:, 0]
        gap.append(dict(policy=algo, too_far_share=100 * far.mean(), gap_m_median=float(np.median(err[far])),
                        leader_speed=float(v_l[far].mean()), follower_speed=float(z["speed"][:, 1:][far].mean()),
                        speed_action=float(a_f[far].mean()), planner_action_same_obs=float(z["act_planner"][:, 1:, 0][far].mean()),
                        action_to_close_in_100_steps=float(need[far].mean()),
                        offset_needed=float((need - a_f)[far].mean()),
                        at_plus1=100 * float((a_f[far] > 0.95).mean())))  # fmt: skip
    return resp, gap, curves


def table3_obs(data) -> list[dict]:
    """How the observed slot error resolves distance: v / (|v| + 100 m) per component, |s| / (|s| + 100 m) as the
    slot distance (observation columns 11-14), at the slot errors the followers fly at."""
    rows = []
    for tag, algo, cond in TAGS:
        if not tag.endswith("learned_all") and tag != "planner_all":
            continue
        _, z = data[tag]
        s_obs = z["obs_ref"][:, 1:, 7].astype(float).ravel()  # observed (squashed) slot distance
        s_m = 100.0 * s_obs / np.maximum(1.0 - s_obs, 1e-9)
        med = float(np.median(s_m))
        rows.append(dict(policy=algo, slot_error_median_m=med, slot_obs_median=float(np.median(s_obs)),
                         obs_change_per_100m_at_median=float(100.0 * 100.0 / (med + 100.0) ** 2),
                         share_slot_error_over_300m=100 * float((s_m > 300).mean()),
                         share_in_slot_30m=100 * float((s_m <= 30).mean())))  # fmt: skip
    return rows


def figures(t1, risk_curves, resp_curves, data) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.6))
    ax = axes[0]
    labels = ["d: planner/planner", "c: PE learned", "a: PE lead + pl. fol.", "b: pl. lead + PE fol.",
              "c: MA learned", "a: MA lead + pl. fol.", "b: pl. lead + MA fol."]  # fmt: skip
    y = np.arange(len(t1))
    ax.barh(y - 0.2, [r["FKR"] for r in t1], 0.4, label="FKR %", color="C0")
    ax.barh(y + 0.2, [r["in_tol"] for r in t1], 0.4, label="follower-steps in +-10 % %", color="C1")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("%")
    ax.legend(fontsize=7)
    ax.set_title("(1) which side limits FKR (50 validation seeds)", fontsize=8)
    ax = axes[1]
    bins = np.linspace(-1, 3, 41)
    for tag, lab, c in (("planner_all", "planner followers (d)", "k"), ("pemaddpg_learned_all", "PE-MADDPG (c)", "C0"),
                        ("maddpg_learned_all", "MADDPG (c)", "C2"), ("pemaddpg_lead_planner", "PE fol., planner lead (b)", "C3")):  # fmt: skip
        _, z = data[tag]
        e = ((z["dist"] - 300.0) / 300.0).ravel()
        ax.hist(np.clip(e, -1, 3), bins, density=True, histtype="step", color=c, label=lab)
    ax.axvspan(-0.1, 0.1, color="0.85")
    ax.set_xlabel("(d - d_form) / d_form (clipped at 3)")
    ax.set_ylabel("density of follower-steps")
    ax.legend(fontsize=7)
    ax.set_title("followers' formation error", fontsize=8)
    fig.tight_layout()
    fig.savefig(ROOT / "fig_conditions.png", dpi=90)
    plt.close(fig)

    fig, axes = plt.subplots(1, 2, figsize=(9.5, 3.6))
    ax = axes[0]
    edges = np.array([-1, -0.1, 0.1, 0.3, 0.5, 1.0, 1.5, 2.5])
    for who, c in (("learned followers", "C0"), ("planner followers", "k")):
        E, NEAR, COLL, _ = risk_curves[who]
        mid, near, coll = [], [], []
        for lo, hi in zip(edges[:-1], edges[1:]):
            m = (E >= lo) & (E < hi)
            if m.sum() < 200:
                continue
            mid.append(0.5 * (lo + hi))
            near.append(100 * NEAR[m].mean())
            coll.append(1000 * COLL[m].mean())
        ax.plot(mid, near, "o-", color=c, label=f"{who}: within 30 m of a building, %")
        ax.plot(mid, coll, "s--", color=c, label=f"{who}: own failures per 1000 steps")
    ax.axvspan(-0.1, 0.1, color="0.85")
    ax.set_xlabel("(d - d_form) / d_form")
    ax.legend(fontsize=6)
    ax.set_title("(2) risk against formation error (all conditions)", fontsize=8)
    ax = axes[1]
    for algo, c in (("PE-MADDPG", "C0"), ("MADDPG", "C2"), ("planner", "k")):
        e, m, pm = resp_curves[algo]
        mids = 0.5 * (e[:-1] + e[1:])
        ax.plot(mids, m, "o-", color=c, label=f"{algo} followers' speed action")
    e, m, pm = resp_curves["PE-MADDPG"]
    ax.plot(0.5 * (e[:-1] + e[1:]), pm, "x:", color="k", label="planner's action on PE-MADDPG's obs")
    ax.set_xlabel("observed slot vector, forward component (m; + = slot ahead)")
    ax.set_ylabel("speed action (-1: 0 m/s, +1: 18 m/s)")
    ax.legend(fontsize=6)
    ax.set_title("(3) speed action against the observed slot error", fontsize=8)
    fig.tight_layout()
    fig.savefig(ROOT / "fig_risk_response.png", dpi=90)
    plt.close(fig)


def main() -> None:
    th.set_num_threads(1)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())
    data = {tag: load(tag) for tag, _, _ in TAGS}
    t1 = table1(data)
    write("t1_conditions", t1)
    print("## Table 1\n" + md(t1, list(t1[0])))
    t2, cf = table2(data)
    write("t2_follower_terms", t2)
    write("t2_counterfactual", cf)
    print("## Table 2a\n" + md(t2, list(t2[0])))
    print("## Table 2b\n" + md(cf, list(cf[0])))
    risk, curves = table2_risk(data)
    write("t2_risk_vs_error", risk)
    print("## Table 2c\n" + md(risk, list(risk[0])))
    t2s = table2_scale(data)
    write("t2_return_scale", t2s)
    print("## Table 2d\n" + md(t2s, list(t2s[0])))
    trav = follower_travel(data)
    write("t2_follower_travel", trav)
    print("## Table 2e\n" + md(trav, list(trav[0])))
    noise_tags = sorted(p.name[: -len(".episodes.csv")] for p in DATA.glob("*_noise*.episodes.csv"))
    data_noise = {tag: load(tag) for tag in noise_tags}
    data_noise = {**{t: data[t] for t in ("planner_all", "pemaddpg_learned_all", "pemaddpg_lead_learned",
                                         "maddpg_learned_all", "maddpg_lead_learned")}, **data_noise}  # fmt: skip
    t2n = table2_noise(data_noise)
    write("t2_noise_risk", t2n)
    print("## Table 2f\n" + md(t2n, list(t2n[0])))
    resp, gap, rcurves = table3(data)
    write("t3_response", resp)
    write("t3_gap", gap)
    print("## Table 3a\n" + md(resp, list(resp[0])))
    print("## Table 3b\n" + md(gap, list(gap[0])))
    t3o = table3_obs(data)
    write("t3_observation", t3o)
    print("## Table 3c\n" + md(t3o, list(t3o[0])))
    figures(t1, curves, rcurves, data)
    print("uptime:", subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip())


if __name__ == "__main__":
    main()
