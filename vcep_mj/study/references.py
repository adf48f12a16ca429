"""Reference learners a user would pick instead: Stable-Baselines3 TD3 and SAC, with their default
settings and with the tuned network size, trained on the study's env and evaluated the same way
(the same layouts, episodes and seeds as the study's jobs). Their rows stand beside the replay
variants in a report; they keep their own replay buffers (SB3's default of a million transitions)
and are not part of the capacity verdict.

Optional: without `stable_baselines3` installed (`pip install -e ".[bench]"`) the rows are
skipped, and the report says so. Finished runs are kept as `<study>/jobs/ref_<name>_seed<s>.json`
and reused under the same definition, SB3 version and study code fingerprint.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from vcep_mj.fileio import atomic_write_json

REFERENCES = {
    "sb3_td3": ("TD3", {}),
    "sb3_sac": ("SAC", {}),
    "sb3_td3_64": ("TD3", {"policy_kwargs": {"net_arch": [64, 64]}}),
    "sb3_sac_64": ("SAC", {"policy_kwargs": {"net_arch": [64, 64]}}),
}
"""name: (SB3 algorithm, keyword arguments over its defaults): defaults, and the tuned 64-64 size."""


def sb3_version() -> str | None:
    """The installed Stable-Baselines3 version, or None when it is not installed."""
    try:
        import stable_baselines3
    except ImportError:
        return None
    return str(stable_baselines3.__version__)


def run_reference(name: str, seed: int, budgets: list[int], overrides: dict) -> dict:
    """Train reference `name` for max(budgets) episodes on the study's training env, evaluating
    its deterministic policy after each budget; a result shaped like a study job's."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from vcep_mj.config import Config
    from vcep_mj.training import evaluate, make_env

    algorithm, kwargs = REFERENCES[name]
    cfg = Config.from_dict({**Config().to_dict(), **overrides, "seed": seed})
    torch.set_num_threads(max(1, cfg.torch_threads))
    env = make_env(cfg)
    eval_envs = {layout: make_env(cfg, layout=layout) for layout in cfg.eval_layouts}
    budgets = sorted(budgets)
    curve: dict[str, list] = {"episode": [], "return": [], "success": []}
    evals: dict[str, dict] = {}

    class Episodes(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.total = 0.0

        def _on_step(self) -> bool:
            self.total += float(self.locals["rewards"][0])
            if not self.locals["dones"][0]:
                return True
            info = self.locals["infos"][0]
            curve["episode"].append(len(curve["episode"]) + 1)
            curve["return"].append(self.total)
            curve["success"].append(int(bool(info.get("is_success", False))))
            self.total = 0.0
            episode = len(curve["episode"])
            if episode in budgets:

                def policy(obs):
                    return self.model.predict(obs, deterministic=True)[0]

                evals[str(episode)] = {
                    layout: evaluate(e, policy, cfg.eval_episodes, seed) for layout, e in eval_envs.items()
                }
            return episode < budgets[-1]

    model = getattr(stable_baselines3, algorithm)("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    t0 = time.perf_counter()
    # Episodes end by the env (goal, time limit); the step bound only guards against a runaway.
    model.learn(total_timesteps=budgets[-1] * cfg.max_episode_steps + 1, callback=Episodes())
    return {"curve": curve, "evals": evals, "wall_s": time.perf_counter() - t0}


def reference_results(
    study_dir: Path,
    names: list[str],
    seeds: list[int],
    budgets: list[int],
    overrides: dict,
    code: str,
    log=print,
    workers: int = 1,
    run_missing: bool = True,
) -> tuple[dict[str, list[dict]], str | None]:
    """Per reference name, its runs (one per seed, finished ones reused, the missing ones trained
    on `workers` processes at once, each written as it finishes); or ({}, a note) when SB3 is not
    installed. With `run_missing=False`, only the finished runs (`compare.py --report-only`), and a
    note naming the missing ones."""
    version = sb3_version()
    if version is None:
        return {}, 'Stable-Baselines3 is not installed (`pip install -e ".[bench]"`): reference rows skipped.'
    done: dict[tuple[str, int], dict] = {}
    missing: list[tuple[str, int, dict, Path]] = []
    for name in names:
        if name not in REFERENCES:
            raise ValueError(f"unknown reference {name!r}; allowed: {list(REFERENCES)}")
        for seed in seeds:
            definition = {"name": name, "seed": seed, "budgets": sorted(budgets), "overrides": overrides}
            key = {"definition": definition, "sb3": version, "code": code}
            path = Path(study_dir) / "jobs" / f"ref_{name}_seed{seed}.json"
            if path.exists():
                try:
                    stored = json.loads(path.read_text())
                    if {k: stored.get(k) for k in key} == key:
                        done[(name, seed)] = stored
                        continue
                except ValueError:
                    pass
            missing.append((name, seed, key, path))

    def keep(name: str, seed: int, key: dict, path: Path, run: dict) -> None:
        done[(name, seed)] = {**key, **run}
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(path, done[(name, seed)], indent=None)
        log(f"reference {name}, seed {seed}: done in {run['wall_s']:.0f} s")

    if missing and run_missing:
        for name, seed, _, _ in missing:
            log(f"reference {name}, seed {seed}: training {max(budgets)} episodes")
        if workers <= 1 or len(missing) == 1:
            for name, seed, key, path in missing:
                keep(name, seed, key, path, run_reference(name, seed, budgets, overrides))
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(min(workers, len(missing)), mp_context=mp.get_context("spawn")) as pool:
                futures = {pool.submit(run_reference, m[0], m[1], budgets, overrides): m for m in missing}
                for future in as_completed(futures):
                    keep(*futures[future], future.result())
    out: dict[str, list[dict]] = {}
    for name in names:
        for seed in seeds:
            if (name, seed) in done:
                out.setdefault(name, []).append({"seed": seed, **done[(name, seed)]})
    left = [f"{name} seed {seed}" for name, seed, _, _ in missing if (name, seed) not in done]
    note = (
        f"reference runs not run yet: {', '.join(left)} "
        "(a run of compare.py without --report-only or --no-references trains them)."
    )
    return out, (note if left else None)
