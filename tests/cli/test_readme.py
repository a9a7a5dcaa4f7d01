"""The README's promises that can be checked mechanically."""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_variable_tables_are_generated_from_the_current_model_descriptions(built):
    from deasense.cli.commands import BEGIN, END, readme_variables
    text = (ROOT / "README.md").read_text()
    block = BEGIN + text.split(BEGIN, 1)[1].split(END, 1)[0] + END
    assert block == readme_variables(), "run `deasense variables --readme` after changing a core"


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    assert "make test" in readme and "make run" in readme
    assert "make test" in (ROOT / ".ci" / "run").read_text()


def _readme_code_lines(prefix):
    """Lines of the README's code blocks that start with ``prefix`` (comments stripped)."""
    import re
    text = (ROOT / "README.md").read_text()
    out = []
    for block in re.findall(r"```(?:sh|bash|console)?\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split(" #", 1)[0].strip()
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
    assert len(lines) >= 5, lines
    for line in lines:
        try:
            main(shlex.split(line)[1:])
        except Parsed:
            continue
        except SystemExit as exc:
            raise AssertionError(f"README line {line!r} is refused by the CLI (exit {exc.code})")
        raise AssertionError(f"README line {line!r} ran instead of only parsing")


def test_files_the_readme_names_exist_after_the_build(built):
    """Every ssp/... and fmus/... file the README names is produced by the build."""
    import re
    text = (ROOT / "README.md").read_text()
    names = set(re.findall(r"\b((?:ssp|fmus)/[\w./-]*\w\.(?:ssp|fmu|ssv|ssd|csv))\b", text))
    assert len(names) >= 8, names
    missing = sorted(n for n in names if not (ROOT / n).exists())
    assert not missing, f"the README names files the build does not make: {missing}"
