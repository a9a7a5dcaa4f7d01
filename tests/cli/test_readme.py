"""The README's promises that can be checked mechanically."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _readme() -> str:
    return (ROOT / "README.md").read_text()


def test_ci_runs_the_readme_test_command():
    readme = _readme()
    assert "make test" in readme and "make run" in readme
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def test_the_two_commands_are_make_targets():
    targets = set(re.findall(r"^([\w-]+):", (ROOT / "Makefile").read_text(), re.M))
    block = re.search(r"## The two commands\n.*?```sh\n(.*?)```", _readme(), re.S).group(1)
    commands = [ln.split("#", 1)[0].split() for ln in block.splitlines()]
    commands = [c for c in commands if c]
    assert [c[:2] for c in commands] == [["make", "run"], ["make", "test"]]
    assert {"run", "test", "docs"} <= targets


def _readme_code_lines(prefix):
    """Lines of the README's code blocks that start with ``prefix`` (comments stripped)."""
    out = []
    for block in re.findall(r"```(?:sh|bash|console)?\n(.*?)```", _readme(), re.S):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
            if line.startswith("cd ") and "&&" in line:
                line = line.split("&&", 1)[1].strip()
            if line.startswith(prefix):
                out.append(line)
    return out


def test_every_deasense_command_in_the_readme_parses(monkeypatch):
    """Each `deasense ...` line of the README is accepted by the CLI's own parser as written
    (a renamed option or subcommand fails here, not in a user's terminal)."""
    import argparse
    import shlex

    from deasense.cli import main

    class Parsed(Exception):
        pass

    parse = argparse.ArgumentParser.parse_args

    def parse_only(self, args=None, namespace=None):
        raise Parsed(parse(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_only)
    lines = _readme_code_lines("deasense ")
    assert len(lines) >= 10, lines
    for line in lines:
        try:
            main(shlex.split(line)[1:])
        except Parsed:
            continue
        except SystemExit as exc:
            if exc.code == 0 and "--version" in line:  # argparse's version action exits 0
                continue
            raise AssertionError(f"README line {line!r} is refused by the CLI (exit {exc.code})")
        raise AssertionError(f"README line {line!r} ran instead of only parsing")


def test_files_the_readme_names_exist_after_the_build(built):
    """Every ssp/... and fmus/... file the README names is produced by the build."""
    names = set(re.findall(r"\b((?:ssp|fmus)/[\w./-]*\w\.(?:ssp|fmu|ssv|ssd|csv))\b", _readme()))
    assert len(names) >= 8, names
    missing = sorted(n for n in names if not (ROOT / n).exists())
    assert not missing, f"the README names files the build does not make: {missing}"


def test_the_readme_table_iv_has_the_papers_numbers_and_every_validation_run():
    """The README's Table IV: one row per validation run with the paper's mean / RMS / peak as
    the project holds them (deasense.cosim.experiments), and the simulation's figures in the
    same shape beside them."""
    from deasense.cosim.experiments import EXPERIMENTS
    block = _readme().split("<!-- BEGIN TABLE IV -->", 1)[1].split("<!-- END TABLE IV -->", 1)[0]
    rows = {cells[0]: cells[1:] for cells in
            ([c.strip() for c in ln.strip().strip("|").split("|")] for ln in block.splitlines()
             if ln.startswith("| ") and not ln.startswith("| experiment"))}
    runs = [e for e in EXPERIMENTS.values() if e.paper_errors]
    assert sorted(rows) == sorted(e.title for e in runs)
    triple = re.compile(r"^-?\d+\.\d\d / \d+\.\d\d / \d+\.\d\d$")
    for e in runs:
        paper, sim, quiet, best = rows[e.title]
        assert [float(x) for x in paper.split(" / ")] == list(e.paper_errors), e.title
        assert triple.match(sim) and triple.match(quiet), e.title
        # without the noise no figure is larger than with it (the noise adds in quadrature)
        assert all(float(q) <= float(s) + 1e-9 for q, s in zip(quiet.split(" / ")[1:],
                                                                 sim.split(" / ")[1:])), e.title
        assert re.match(r"^\d+\.\d\d / \d+\.\d\d$", best), e.title
