"""Does a rerun of a study reproduce the stored jobs of an earlier commit bit for bit?

    python scripts/check_rerun.py tuned 4e09385      # studies/tuned/jobs/ now against that commit's

For each job file of `studies/<study>/jobs/` at COMMIT, compares the numbers a job computed (its
training curve, its evaluations, its success curve and its env steps) with the file on disk now,
and prints the jobs that differ and a count. A job whose code fingerprint did not change is not a
rerun and is named as such. Used to check that code changes that should not move a number did not
(README, Determinism).

    python scripts/check_rerun.py paper adf394a --retrain 4

With `--retrain N`, it also trains the first N episodes of that commit's chains (jobs from
episode 1) again with the `vcep_mj` this process imports, on this machine, and says for each
whether its training returns equal the stored ones, or the first episode where they differ. Run it
from a checkout of that commit to tell a code change from a machine change: with the commit's own
code on the path (`git worktree add /tmp/at adf394a && cd /tmp/at && PYTHONPATH=. python
/path/to/scripts/check_rerun.py paper adf394a --retrain 4`), a difference is the machine's."""

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

KEYS = ("curve", "evals", "curve_evals", "env_steps")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", help="a study folder name under studies/")
    p.add_argument("commit", help="the git commit whose stored jobs to compare with")
    p.add_argument("--retrain", type=int, default=0, metavar="N", help="also retrain the first N episodes")
    args = p.parse_args()
    if args.retrain < 0:
        raise SystemExit(f"--retrain must be >= 0 episodes, got {args.retrain}")
    listing = subprocess.run(
        ["git", "ls-tree", "--name-only", args.commit, f"studies/{args.study}/jobs/"],
        capture_output=True,
        text=True,
    )
    if listing.returncode != 0:
        raise SystemExit(f"git ls-tree {args.commit}: {listing.stderr.strip()}")
    names = [name for name in listing.stdout.split() if name.endswith(".json")]
    if not names:
        raise SystemExit(f"{args.commit} has no job files in studies/{args.study}/jobs/")
    stored = {}
    for name in names:
        shown = subprocess.run(["git", "show", f"{args.commit}:{name}"], capture_output=True, text=True)
        stored[name] = json.loads(shown.stdout)
    if args.retrain:
        retrain(stored, args.retrain)
    same = differ = missing = 0
    for name, old in stored.items():
        path = Path(name)
        if not path.exists():
            missing += 1
            continue
        new = json.loads(path.read_text())
        if new.get("code") == old.get("code"):
            print(f"{path.name}: the same code fingerprint {new.get('code')}: not a rerun")
        elif all(new.get(k) == old.get(k) for k in KEYS):
            same += 1
        else:
            differ += 1
            print(f"{path.name}: differs in {[k for k in KEYS if new.get(k) != old.get(k)]}")
    print(f"{args.study}: {same} jobs equal bit for bit ({', '.join(KEYS)}), {differ} differ, {missing} not on disk")


def retrain(stored: dict[str, dict], episodes: int) -> None:
    """Train the first `episodes` episodes of the stored chains again, in lockstep groups of up to 10
    as a study does (bit for bit what each trains alone), and compare their training returns."""
    import vcep_mj
    from vcep_mj.study.plan import code_fingerprint
    from vcep_mj.study.worker import run_group

    chains = {
        name: r for name, r in stored.items() if r["job"]["first_episode"] == 1 and r["job"]["last_episode"] >= episodes
    }
    print(f"retraining episodes 1..{episodes} of {len(chains)} chains with {Path(vcep_mj.__file__).parent}")
    print(f"code fingerprint here {code_fingerprint()}; stored {sorted({r.get('code') for r in chains.values()})}")
    names = sorted(chains)
    equal = 0
    with tempfile.TemporaryDirectory() as tmp:
        for start in range(0, len(names), 10):
            group = names[start : start + 10]
            jobs = [
                {**chains[n]["job"], "last_episode": episodes, "eval_at": [], "curve_at": [], "checkpoint_at": []}
                for n in group
            ]
            for name, result in zip(group, run_group(jobs, tmp), strict=True):
                now, then = result["curve"]["return"], chains[name]["curve"]["return"][:episodes]
                first = next((i for i, (a, b) in enumerate(zip(now, then, strict=True)) if a != b), None)
                if first is None:
                    equal += 1
                else:
                    ep, a, b = result["curve"]["episode"][first], now[first], then[first]
                    print(f"{Path(name).name}: retrained return differs from episode {ep}: {a!r} vs {b!r}")
    print(f"retrained: {equal} of {len(names)} chains equal the stored returns over episodes 1..{episodes}")


if __name__ == "__main__":
    main()
