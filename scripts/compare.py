"""The replay-capacity studies, with many seeds and confidence intervals. A study is a TOML file
(`vcep_mj/study/definitions/`: `paper`, the paper's comparison of DDPG-nature, -other and -vcep at
100 to 2000 episodes with 10 seeds, the default; `tuned`; `generalise`; or your own file, see
`vcep_mj.study.definition`); flags override its seeds, budgets and variants.

    python scripts/compare.py                               # the paper study
    python scripts/compare.py --study tuned                 # another shipped study (or a .toml path)
    python scripts/compare.py --quick                       # a tiny study in a couple of minutes
    python scripts/compare.py --seeds 5 --budgets 100 500   # a smaller paper study
    python scripts/compare.py --backend ray --address HEAD:6379

Writes into the study folder (default `studies/<study>`, `studies/quick` with --quick): one figure
per budget (reward per episode, smoothed, mean and 95% t-interval over seeds), a capacity figure,
`results.md` and `results.csv` (final deterministic evaluation: IQM with stratified-bootstrap 95%
CIs, the mean success beside it, probability that vcep beats nature and other), the same for the
held-out layouts, wall times,
machine, versions and the command, and `baselines.json` (the scripted rules' evaluations, reused by
the next report under the same code). `--report docs/results/paper.md` also writes the report there
(with copies of its figures), and `--index docs/RESULTS.md` rewrites the index of the reports in that
folder.
Started again, a study skips the jobs it has finished (`jobs/*.json`). Seeds of the same job train
together in one worker, `--group-size` at a time, in lockstep (`vcep_mj.training.train_episodes`:
each seed computes what it would alone). See `vcep_mj.study.plan` for the work plan; the tables,
verdicts and figures are `vcep_mj.study.report`.
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from pathlib import Path

from vcep_mj.buffer import VARIANTS
from vcep_mj.cli import ArgumentParser, fail
from vcep_mj.errors import VcepError
from vcep_mj.study import (
    LocalBackend,
    RayBackend,
    load_done,
    plan,
    record_invocation,
    run_study,
    write_index,
    write_report,
)
from vcep_mj.study.definition import is_variant, load_study, study_names, with_changes
from vcep_mj.study.plan import code_fingerprint
from vcep_mj.study.references import reference_results

QUICK = {
    "seeds": 2,
    "budgets": [6, 12],
    "curve_every": 3,
    # C0 = 200 so that the capacity matters within a few short episodes.
    "overrides": {"max_episode_steps": 60, "learning_starts": 100, "eval_episodes": 2, "buffer_c0": 200},
}


def _run(args, out: Path, jobs: list, backend) -> tuple[dict, dict]:
    """The jobs' results and errors: run what is missing, or with --report-only, nothing."""
    if not args.report_only:
        return run_study(out, jobs, backend, group_size=args.group_size)
    why: list[str] = []
    results = load_done(out, jobs, log=why.append)
    if not results:  # an empty report would replace the one on disk: say why instead
        reasons = "; ".join(why[:2]) + (f"; and {len(why) - 2} more" if len(why) > 2 else "")
        fail(
            f"--report-only: none of the study's {len(jobs)} jobs is stored in {out / 'jobs'} for today's code "
            f"and study definition ({reasons or 'no job files'}); no report written. "
            "Run the study without --report-only to compute them."
        )
    return results, {j.job_id: "not run yet (--report-only)" for j in jobs if j.job_id not in results}


def main() -> int:
    p = ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--study", default="paper", help=f"a shipped study {study_names()} or a study .toml file")
    p.add_argument("--seeds", type=int, default=None, help="seeds per variant and budget (default: the study's)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--budgets", type=int, nargs="+", default=None, help="(default: the study's)")
    p.add_argument("--variants", nargs="+", default=None, help="nature, other, vcep, fixed<N> (default: the study's)")
    p.add_argument("--out", type=Path, default=None, help="study folder (default: studies/<study> or studies/quick)")
    p.add_argument("--report", type=Path, default=None, help="also write the report here (e.g. docs/results/paper.md)")
    p.add_argument(
        "--index",
        type=Path,
        default=None,
        help="with --report: rewrite this index of every report in its folder (e.g. docs/RESULTS.md)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="two seeds, budgets 6 and 12, short episodes, C0 = 200, at most 4 evaluation layouts, one reference",
    )
    p.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p.add_argument(
        "--group-size", type=int, default=10, help="seeds trained in lockstep in one worker process (default: 10)"
    )
    p.add_argument("--backend", choices=["local", "ray"], default="local")
    p.add_argument("--address", default=None, help="Ray head address (with --backend ray)")
    p.add_argument("--bootstrap-reps", type=int, default=2000)
    p.add_argument("--report-only", action="store_true", help="run nothing; report the jobs already done")
    p.add_argument(
        "--no-references",
        action="store_true",
        help="train the study's jobs but no reference learner (SB3); report the reference runs already done",
    )
    args = p.parse_args()
    try:
        study = load_study(args.study)
    except VcepError as err:
        fail(str(err))
    if args.quick:
        args.seeds, args.budgets = QUICK["seeds"], QUICK["budgets"]
        # Quick: also at most four evaluation layouts, and one reference learner with one seed.
        study = with_changes(
            study,
            overrides={**study.overrides, **QUICK["overrides"]},
            eval_layouts=study.evaluation_layouts()[:4],
            curve_every=QUICK["curve_every"],
            references=study.references[:1],
            reference_seeds=1,
        )
    if any(b < 1 for b in args.budgets or []) or (args.seeds is not None and args.seeds < 1):
        print(f"error: budgets and --seeds must be >= 1, got {args.budgets} and {args.seeds}", file=sys.stderr)
        return 2
    seeds = list(study.seeds) if args.seeds is None else list(range(args.first_seed, args.first_seed + args.seeds))
    budgets = sorted(set(args.budgets or study.budgets))
    bad = [v for v in args.variants or [] if not is_variant(v)]
    if bad:
        fail(f"--variants: {bad} are not variants; allowed: {list(VARIANTS)} or fixed<N> (a fixed capacity N)")
    args.variants = args.variants or list(study.variants)
    try:
        overrides = study.run_overrides()
    except VcepError as err:
        fail(str(err))
    out = args.out or Path("studies") / ("quick" if args.quick else study.name)
    out.mkdir(parents=True, exist_ok=True)
    jobs = plan(args.variants, seeds, budgets, overrides, out, curve_every=study.curve_every)
    n_episodes = sum(j.last_episode - j.first_episode + 1 for j in jobs)
    print(f"{len(jobs)} jobs, {n_episodes} training episodes in all, into {out}")
    backend = RayBackend(args.address) if args.backend == "ray" else LocalBackend(args.workers)
    already = len(load_done(out, jobs, log=lambda *_: None))
    t0 = time.perf_counter()
    try:
        results, errors = _run(args, out, jobs, backend)
    except VcepError as err:
        fail(str(err))
    wall = time.perf_counter() - t0
    command = ("python scripts/compare.py " + " ".join(shlex.quote(a) for a in sys.argv[1:])).strip()
    workers = getattr(backend, "workers", "Ray")
    if len(results) > already:  # this invocation computed jobs: record how long it took
        record_invocation(
            out / "jobs" / "invocations.jsonl", command, len(results) - already, wall, workers, args.group_size
        )
    references, reference_note = {}, None
    # The references train to the study's reference_budgets among this run's budgets (all in --quick).
    chosen = study.reference_budgets if study.reference_budgets is not None and not args.quick else budgets
    ref_budgets = [b for b in budgets if b in chosen]
    if study.references and not ref_budgets:
        reference_note = (
            f"no reference budget {list(chosen)} among this run's budgets {budgets}: reference rows skipped."
        )
    elif study.references:
        ref_seeds = seeds[: study.reference_seeds]
        references, reference_note = reference_results(
            out,
            list(study.references),
            ref_seeds,
            ref_budgets,
            overrides,
            code_fingerprint(),
            workers=workers if isinstance(workers, int) else 1,
            run_missing=not (args.report_only or args.no_references),
        )
    report = write_report(
        out,
        results,
        errors,
        variants=args.variants,
        seeds=seeds,
        budgets=budgets,
        overrides=overrides,
        n_jobs=len(jobs),
        n_episodes=n_episodes,
        jobs_run=len(results) - already,
        wall=wall,
        workers=workers,
        group_size=args.group_size,
        command=command,
        reps=args.bootstrap_reps,
        report_path=args.report,
        title=study.description or study.name,
        references=references,
        reference_note=reference_note,
        preset=study.preset,
    )
    print(report)
    if args.report:
        print(f"wrote {args.report} and its figures")
        if args.index:
            write_index(args.report.parent, args.index)
            print(f"wrote {args.index}")
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
