"""Does a rerun of a study reproduce the stored jobs of an earlier commit bit for bit?

    python scripts/check_rerun.py tuned 4e09385      # studies/tuned/jobs/ now against that commit's

For each job file of `studies/<study>/jobs/` at COMMIT, compares the numbers a job computed (its
training curve, its evaluations, its success curve and its env steps) with the file on disk now,
and prints the jobs that differ and a count. A job whose code fingerprint did not change is not a
rerun and is named as such. Used to check that code changes that should not move a number did not
(README, Determinism)."""

import argparse
import json
import subprocess
from pathlib import Path

KEYS = ("curve", "evals", "curve_evals", "env_steps")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", help="a study folder name under studies/")
    p.add_argument("commit", help="the git commit whose stored jobs to compare with")
    args = p.parse_args()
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
    same = differ = missing = 0
    for name in names:
        shown = subprocess.run(["git", "show", f"{args.commit}:{name}"], capture_output=True, text=True)
        old = json.loads(shown.stdout)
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


if __name__ == "__main__":
    main()
