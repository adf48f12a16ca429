"""The flag generator: every Config field becomes a flag of the right type, optional values included."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import pytest

from vcep_mj.cli import UsageError, add_config_flags, config_from_args, given_flags
from vcep_mj.config import Config


@dataclass
class _Every:
    rate: float | None = None
    """an optional float"""
    count: int | None = 3
    """an optional int"""
    name: str | None = None
    sizes: tuple[float, ...] = (1.0,)
    flag: bool = False
    plain: float = 0.5


def _parser(cls=Config) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_config_flags(p, cls=cls)
    return p


def test_every_type_the_generator_takes_parses():
    args = _parser(_Every).parse_args(
        ["--rate", "0.25", "--count", "none", "--name", "x", "--sizes", "1", "2.5", "--flag", "--plain", "2"]
    )
    assert (args.rate, args.count, args.name, args.sizes, args.flag, args.plain) == (
        0.25,
        None,
        "x",
        [1.0, 2.5],
        True,
        2.0,
    )
    assert _parser(_Every).parse_args(["--rate", "none"]).rate is None
    with pytest.raises(SystemExit):
        _parser(_Every).parse_args(["--rate", "fast"])


def test_a_type_the_generator_lacks_is_named():
    @dataclass
    class Odd:
        table: dict | None = None

    with pytest.raises(TypeError, match="field 'table'"):
        _parser(Odd)


def test_every_config_field_has_a_flag_and_flags_override_defaults():
    p = _parser()
    args = p.parse_args(["--capacity-ceiling", "7000", "--hidden-sizes", "32", "32", "--no-video", "--gamma", "0.99"])
    cfg = config_from_args(args)
    assert (cfg.capacity_ceiling, cfg.hidden_sizes, cfg.video, cfg.gamma) == (7000, (32, 32), False, 0.99)
    assert sorted(given_flags(args)) == ["capacity_ceiling", "gamma", "hidden_sizes", "video"]
    assert config_from_args(p.parse_args(["--capacity-ceiling", "none"])).capacity_ceiling is None
    with pytest.raises(UsageError, match="gamma"):
        config_from_args(p.parse_args(["--gamma", "1.5"]))
