"""What the README and the help texts promise a newcomer holds: every option a command is said to take exists,
help texts state each default once, the simulate default works on every robot, the examples run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from impactid.cli import COMMANDS, build_parser

from conftest import call
from test_realdata import DATA, needs_data

ROOT = Path(__file__).resolve().parent.parent


def _help(command: str) -> str:
    parser = build_parser()
    sub = next(a for a in parser._actions if hasattr(a, "choices") and isinstance(a.choices, dict))  # noqa: SLF001
    return sub.choices[command].format_help()


@pytest.mark.parametrize("command", COMMANDS)
def test_help_states_each_default_once_and_never_none(command):
    text = " ".join(_help(command).split())
    assert "(default: None)" not in text and "(default: False)" not in text, text
    for option in re.split(r"\s(?=--)", text):
        assert option.count("default") <= 1, option


def test_sweep_help_names_the_files_it_writes_and_chunk_matches_the_readme():
    text = " ".join(_help("sweep").split())
    assert "sweep.csv" in text and "results.csv" not in text
    from impactid.comparison.executors import CHUNKS_PER_WORKER

    assert f"about {CHUNKS_PER_WORKER} tasks per worker" in text
    readme = (ROOT / "README.md").read_text()
    assert f"about {CHUNKS_PER_WORKER} per worker per phase" in readme


def test_every_command_the_readme_gives_robot_to_takes_it():
    readme = " ".join((ROOT / "README.md").read_text().split())
    sentence = re.search(r"`--robot panda\|iiwa\|ur5\|ur10\|path/to.urdf` works in (.*?);", readme).group(1)
    named = re.findall(r"`(\w+)", sentence)
    assert named and "bench" not in named
    for command in named:
        assert "--robot" in _help(command), command
    assert "--robot" not in _help("bench")


@pytest.mark.parametrize("robot,link", [("panda", 7), ("ur5", 6), ("planar3", 3)])
def test_simulate_defaults_to_an_impact_on_the_last_link(robot, link, tmp_path, capsys):
    out = tmp_path / "run.csv"
    code, stdout, err = call(capsys, "simulate", "--robot", robot, "--out", str(out))
    assert code == 0 and f"impact on link {link}" in stdout, err


def test_the_readme_promises_no_timings_of_another_machine():
    readme = (ROOT / "README.md").read_text()
    quick = readme[readme.index("## Quick start"):readme.index("## Results")]
    assert not re.search(r"about \d+ (s|minutes)", quick), quick


@needs_data
def test_the_readmes_real_log_commands_run_from_the_repository_root(tmp_path, capsys, monkeypatch):
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index("## Your robot's logs"):]
    block = block[block.index("```bash") + 7:]
    block = block[:block.index("```")].replace("\\\n", " ")
    monkeypatch.chdir(ROOT)
    for line in block.strip().splitlines():
        args = line.split()[1:]
        if "my_bag/" in args:
            continue
        if "--out" in args:
            i = args.index("--out")
            args[i + 1] = str(tmp_path / Path(args[i + 1]).name)
        if args[0] == "replay":
            args += ["--estimator", "momentum"]
        args = [str(DATA / Path(a).name) if a.startswith("tests/data/") else a for a in args]
        code, out, err = call(capsys, *args)
        assert code == 0, (line, err)
