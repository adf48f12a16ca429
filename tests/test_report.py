"""The study report's tables and verdicts, on results whose answers are known."""

from __future__ import annotations

import csv
import io

import numpy as np

from vcep_mj.study.report import csv_text, learner_line, tables, training_reward, training_table, verdict, wall_table

METRICS = ("success_rate", "return", "collisions", "spl")


def _evals(values: list[float], layout: str = "default") -> list[dict]:
    return [
        {"seed": s, layout: {"success_rate": v / 10, "return": v, "collisions": 1.0, "spl": 0.5}}
        for s, v in enumerate(values)
    ]


def _data(vcep_shift: float, seeds: int = 8, budget: int = 10) -> dict:
    rng = np.random.default_rng(0)
    out = {}
    for v, shift in (("nature", 0.0), ("other", 0.0), ("vcep", vcep_shift)):
        returns = rng.normal(shift, 1.0, size=(seeds, budget))
        out[f"{v}/{budget}"] = {
            "returns": returns,
            "capacity": np.full((seeds, budget), 2000),
            "evals": _evals(list(returns.mean(axis=1))),
        }
    return out


def test_training_reward_is_the_mean_over_the_budget():
    data = _data(0.0)
    np.testing.assert_allclose(training_reward(data, "vcep", 10)[:, 0], data["vcep/10"]["returns"].mean(axis=1))


def test_verdict_names_a_clear_winner_and_a_tie():
    def by_training(data):
        return lambda v, b: training_reward(data, v, b)

    clear = verdict(_data(5.0), [10], by_training(_data(5.0)), reps=300)
    assert clear == [
        f"- 10 episodes: vcep is better than {o} (P(vcep > {o}) = 1.00 [1.00, 1.00])." for o in ("nature", "other")
    ]
    worse = verdict(_data(-5.0), [10], by_training(_data(-5.0)), reps=300)
    assert all("worse than" in line for line in worse)
    tie = _data(0.0)
    tie["vcep/10"] = tie["nature/10"]  # the same seeds: P = 0.5 exactly
    assert all("not distinguishable" in line for line in verdict(tie, [10], by_training(tie), reps=300))


def test_tables_give_the_iqm_of_known_scores_and_the_baseline_row():
    data = _data(0.0)
    constant = _evals([3.0] * 8)
    data["nature/10"]["evals"] = constant
    data["other/10"]["evals"] = _evals([10.0] * 7 + [0.0])  # success 1 but one seed's 0
    rows, lines = tables(
        data,
        ["nature", "other", "vcep"],
        [10],
        ("default",),
        reps=200,
        baselines={"scripted_baseline": _evals([1.0] * 4), "scripted_baseline_path": _evals([2.0] * 3)},
    )
    by_variant = {r["variant"]: r for r in rows}
    assert by_variant["scripted_baseline"]["return"] == 1.0 and by_variant["scripted_baseline"]["seeds"] == 4
    assert by_variant["scripted_baseline_path"]["return"] == 2.0 and by_variant["scripted_baseline_path"]["seeds"] == 3
    assert lines[2].startswith("| scripted baseline | (none) | 4 |")
    assert lines[3].startswith("| scripted baseline, path bearing | (none) | 3 |")
    assert by_variant["nature"]["return"] == 3.0 and by_variant["nature"]["return_lo"] == 3.0
    assert "p_vcep_better" in by_variant["nature"] and "p_vcep_better" not in by_variant["vcep"]
    # The IQM drops the failing seed with the worst quarter; the mean beside it does not.
    assert by_variant["other"]["success_rate"] == 1.0 and by_variant["other"]["success_mean"] == 0.875
    assert by_variant["nature"]["success_mean"] == by_variant["nature"]["success_rate"] == 0.3
    assert lines[0].startswith("| variant | budget | seeds | success_rate | return")
    assert lines[0].endswith("| spl | success, mean | P(vcep > this), return |")
    assert len(lines) == 2 + 2 + 3  # header, rule, two baselines, three variants
    columns, md = training_table(data, ["nature", "vcep"], [10], reps=200)
    assert set(columns) == {("nature", 10), ("vcep", 10)} and len(md) == 4


def test_csv_puts_budget_and_variant_first_and_keeps_every_column():
    rows = [{"variant": "vcep", "budget": 10, "return": 1.5}, {"variant": "nature", "budget": 10, "spl": 0.2}]
    parsed = list(csv.DictReader(io.StringIO(csv_text(rows))))
    assert list(parsed[0]) == ["budget", "variant", "return", "spl"]
    assert parsed[1]["spl"] == "0.2" and parsed[0]["spl"] == ""


def test_wall_table_has_one_row_per_group_longest_first():
    job = {"first_episode": 1, "last_episode": 100}
    groups = {
        ("a_seed0", "a_seed1"): [
            {"job": job, "wall_s": 50.0, "env_steps": 10},
            {"job": job, "wall_s": 50.0, "env_steps": 20},
        ],
        ("b_seed0",): [{"job": job, "wall_s": 80.0, "env_steps": 5}],
    }
    lines = wall_table(groups)
    assert lines[-2] == "| b_seed0 | 100 | 5 | 80 |"
    assert lines[-1] == "| a_seed0 ... a_seed1 (2 seeds) | 100 | 30 | 50 |"


def test_sweep_scores_first_success_and_holding():
    from vcep_mj.study.sweep import seed_scores, summarise

    evals = [
        [{"episode": e, "default": s} for e, s in zip((50, 100, 150, 200), (0.2, 1.0, 0.9, 0.85), strict=True)],
        [{"episode": e, "default": s} for e, s in zip((50, 100, 150, 200), (0.0, 0.96, 0.5, 1.0), strict=True)],
        [{"episode": e, "default": s} for e, s in zip((50, 100, 150, 200), (0.0, 0.1, 0.2, 0.3), strict=True)],
    ]
    result = {"job": {"name": "x", "varied": {"gamma": 0.99}}, "evals": evals, "wall_s": 12.0}
    scores = seed_scores(result, last=2)
    assert [s["first_095"] for s in scores] == [100, 100, None]
    assert [s["held"] for s in scores] == [True, False, False]
    assert scores[0]["final"] == np.mean([0.9, 0.85]) and scores[2]["auc"] == np.mean([0.0, 0.1, 0.2, 0.3])
    row = summarise({"x": result}, ["x"])[-1]
    assert row.startswith("| x | gamma=0.99 | 3 |") and "100 (2/3 seeds)" in row and "| 1/2 |" in row


def test_steady_scores_are_the_tail_mean_and_the_area_under_the_success_curve():
    from vcep_mj.study.results import steady_scores

    # budget 100, evaluations every 10: the last 20% are episodes 90 and 100
    curve = {e: (0.0 if e < 50 else 1.0) for e in range(10, 101, 10)}
    curve[90] = 0.5
    data = {"vcep/100": {"success_curve": [curve, {}]}}
    last, auc = steady_scores(data, "vcep/100", 100)
    assert last.shape == (1, 1) and last[0, 0] == 0.75  # (0.5 + 1.0) / 2; the seed without a curve is left out
    assert auc[0, 0] == sum(curve.values()) / 10


def test_the_learner_line_says_what_the_learner_sees_and_is():
    from vcep_mj.config import build_config

    tuned = learner_line(build_config("tuned").to_dict(), "tuned")
    assert "preset `tuned`" in tuned and "9 rays over +-90 degrees" in tuned and "the previous action" in tuned
    assert "shortest-path bearing" in tuned and "progress reward `geodesic`" in tuned and "gamma 0.99" in tuned
    paper = learner_line(build_config("paper").to_dict(), "paper")
    assert "3 rays over +-45 degrees" in paper and "bearing (" not in paper and "previous action" not in paper
    assert "gamma 0.9, networks 64-64" in paper and "Polyak" not in paper and "Polyak" in tuned
    assert "pre-tanh" not in paper and "a pre-tanh penalty 0.01 on the actor" in learner_line(
        {**build_config("tuned").to_dict(), "actor_pre_tanh_penalty": 0.01}, "tuned"
    )


def test_the_index_flags_a_report_computed_under_other_code(tmp_path):
    from vcep_mj.study.plan import code_fingerprint
    from vcep_mj.study.report import code_line, write_index

    today = code_fingerprint()
    old = "5399652667aadce6"
    assert old != today
    body = ["", "Generated by `x`.", "", "- Wall time: 1 min.", "{code}", "", "## Verdict", "", "- vcep ties.", ""]

    def report(name: str, results: dict | None) -> None:
        code = [code_line(results)] if results is not None else []
        lines = [f"# Replay capacity: {name}", *[line for b in body for line in (code if b == "{code}" else [b])]]
        (tmp_path / f"{name}.md").write_text("\n".join(lines) + "\n")

    report("fresh", {"a": {"code": today}, "b": {"code": today}})
    report("stale", {"a": {"code": old}})
    report("mixed", {"a": {"code": old}, "b": {"code": today}})
    report("unnamed", None)
    index = write_index(tmp_path, tmp_path / "RESULTS.md")
    sections = {s.split("]")[0]: s for s in index.split("## [")[1:]}
    assert set(sections) == {"fresh", "stale", "mixed", "unnamed"}
    assert "Stale" not in sections["fresh"] and f"`{today}`" in sections["fresh"]
    assert f"computed under code {old};" in sections["stale"]
    assert f"computed under code {', '.join(sorted([old, today]))};" in sections["mixed"]
    assert "code that the report does not name" in sections["unnamed"]
    assert all("- vcep ties." in s for s in sections.values())


def test_the_steadier_table_counts_the_seeds_that_never_learn():
    from vcep_mj.study.report import steady_table
    from vcep_mj.study.results import unlearned_seeds

    budget = 100
    learned = {e: 1.0 for e in range(10, 101, 10)}
    never = {e: 0.0 for e in range(10, 101, 10)}
    late_blip = {**never, 90: 0.05}  # one success in the last 20%: not "never"
    curves = [learned, never, learned, late_blip, never]
    data = {
        "vcep/100": {
            "evals": [{"seed": s} for s in range(5)],
            "success_curve": curves,
            "returns": np.zeros((5, budget)),
        }
    }
    assert unlearned_seeds(data, "vcep/100", budget) == [1, 4]
    row = [line for line in steady_table(data, ["vcep"], [budget], reps=200) if line.startswith("| DDPG-vcep")]
    assert row and row[0].endswith("| 2 (seed 1, 4) |")


def test_the_capacity_sweep_shows_the_mean_beside_the_iqm_and_names_ties(tmp_path):
    from vcep_mj.study.report import capacity_sweep

    budget = 100
    learned = {e: 1.0 for e in range(10, 101, 10)}
    never = {e: 0.0 for e in range(10, 101, 10)}

    def entry(finals: list[float], capacity: list[int]) -> dict:
        return {
            "evals": _evals([10 * f for f in finals]),
            "success_curve": [learned if f else never for f in finals],
            "returns": np.zeros((len(finals), budget)),
            "capacity": np.array([capacity] * len(finals)),
            "goals": np.array([[False, bool(f), True] if f else [False] * 3 for f in finals]),
        }

    data = {
        "fixed500/100": entry([1, 0, 1, 1, 1], [500, 500]),  # one seed lost: the IQM of five stays 1
        "fixed32000/100": entry([1, 1, 1, 1, 1], [32000, 32000]),
        "vcep/100": entry([1, 1, 0, 1, 1], [2000, 5715]),
    }
    lines, fig = capacity_sweep(data, ["vcep", "fixed500", "fixed32000"], budget, ("default",), 200, tmp_path)
    text = "\n".join(lines)
    assert "| fixed500 | 500 | 5 | 1.00 [" in text and "| 0.80 [" in text and "| 1 of 5 [0.04, 0.62] |" in text
    assert "| DDPG-vcep | 2000 to 5715 | 5 | 1.00 [" in text
    assert text.count("| 1 of 5 [0.04, 0.62] | 2, 2, never, 2, 2 |") == 1
    assert "the fixed capacities tied best at IQM 1.00: fixed500, fixed32000" in text
    assert "(IQM), 0.80 [" in text and fig is not None and fig.stat().st_size > 0
    assert "- Seeds that never learned (success 0 over the last 20% of training): fixed500 1 of 5, " in text
    assert "fixed32000 0 of 5, DDPG-vcep 1 of 5." in text
    data["fixed500/100"] = entry([1, 0, 0, 1, 1], [500, 500])  # two lost: the IQM drops, no tie
    text = "\n".join(capacity_sweep(data, ["vcep", "fixed500", "fixed32000"], budget, ("default",), 200, tmp_path)[0])
    assert "the best fixed capacity: fixed32000 (1.00 [1.00, 1.00])" in text and "| 2 of 5 [0.12, 0.77] |" in text


def test_the_index_quotes_where_vcep_lands_on_a_capacity_sweep(tmp_path):
    from vcep_mj.study.report import CAPACITY_HEADING, write_index

    lines = ["# Replay capacity: a sweep", "", "## Verdict", "", "- vcep ties.", "", CAPACITY_HEADING, ""]
    lines += ["| replay | capacity |", "|---|---|", "| fixed500 | 500 |", ""]
    lines += ["- DDPG-vcep (capacity 2000 growing to 5715): x."]
    lines += ["", "## Wall time per run", "", "- not a verdict"]
    (tmp_path / "sweep.md").write_text("\n".join(lines) + "\n")
    index = write_index(tmp_path, tmp_path / "RESULTS.md")
    assert "- vcep ties." in index and "- DDPG-vcep (capacity 2000 growing to 5715): x." in index
    assert "| fixed500 | 500 |" not in index and "not a verdict" not in index


def test_reference_rows_stand_beside_the_variants_at_the_budgets_the_references_reached():
    from vcep_mj.study.report import reference_table

    # Success 1.0 on `default` for every DDPG seed, and held out 1.0 but for seed 0's 0.0: an IQM
    # of 1.00 that the mean of 0.75 shows is not every seed. The reference: 0.5 and 0.25.
    data = {
        f"{v}/{b}": {
            "evals": [
                {"seed": s, "default": {"success_rate": 1.0}, "g01": {"success_rate": float(s > 0)}} for s in range(4)
            ]
        }
        for v in ("nature", "vcep")
        for b in (100, 250, 1000)
    }
    runs = [
        {
            "seed": s,
            "wall_s": 60.0 + s,
            "evals": {str(b): {"default": {"success_rate": 0.5}, "g01": {"success_rate": 0.25}} for b in (100, 250)},
        }
        for s in range(3)
    ]
    lines = reference_table(
        {"sb3_td3_64": runs}, [100, 250, 1000], ("default",), ("g01",), 200, data, ["nature", "vcep"]
    )
    rows = [line.split(" | ") for line in lines[2:]]
    # Budgets 100 and 250 only (the reference never reached 1000): two variants and the reference each.
    assert [(r[0], r[1]) for r in rows] == [
        ("| DDPG-nature (this study)", "100"),
        ("| DDPG-vcep (this study)", "100"),
        ("| sb3_td3_64", "100"),
        ("| DDPG-nature (this study)", "250"),
        ("| DDPG-vcep (this study)", "250"),
        ("| sb3_td3_64", "250"),
    ]
    assert rows[0][2:4] == ["4", "1.00 [1.00, 1.00]"]
    assert rows[0][4].startswith("1.00 [") and rows[0][5].startswith("0.75 [")
    assert rows[0][6] == "(lockstep groups) |"
    assert rows[2][2:7] == ["3", "0.50 [0.50, 0.50]", "0.25 [0.25, 0.25]", "0.25 [0.25, 0.25]", "61 |"]


def test_the_index_flags_a_shipped_studys_report_whose_learner_is_not_todays(tmp_path):
    from vcep_mj.config import build_config
    from vcep_mj.study.definition import load_study
    from vcep_mj.study.report import learner_line, write_index

    study = load_study("tuned")
    today = learner_line(study.run_overrides(), study.preset)
    other = learner_line({**study.run_overrides(), "gamma": 0.5}, study.preset)
    assert other != today and build_config("tuned").gamma != 0.5

    def report(name: str, learner: str) -> None:
        lines = [f"# Replay capacity: {name}", "", "Generated by `x`.", "", learner, "", "## Verdict", "", "- ties."]
        (tmp_path / f"{name}.md").write_text("\n".join(lines) + "\n")

    report("tuned", other)  # a shipped study, run under a learner that its file no longer gives
    report("mine", other)  # not a shipped study: nothing to compare with
    index = write_index(tmp_path, tmp_path / "RESULTS.md")
    sections = {s.split("]")[0]: s for s in index.split("## [")[1:]}
    assert "**Stale settings**" in sections["tuned"] and "gamma 0.99" in sections["tuned"]
    assert "Stale settings" not in sections["mine"]
    report("tuned", today)
    assert "Stale settings" not in write_index(tmp_path, tmp_path / "RESULTS.md")
