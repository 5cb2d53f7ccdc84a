"""The README's "Python client" and "Command line" sections are true: the public names
table is ``occrisk.__all__``, and every snippet runs against a real service."""

from __future__ import annotations

import re
import shlex

import pytest

import occrisk
from occrisk import cli

from .conftest import ROOT

README = ROOT / "README.md"


def section(title: str, level: int = 2, text: str | None = None) -> str:
    """The body of the markdown section ``title`` (up to the next heading of its level)."""
    text = README.read_text() if text is None else text
    marks = "#" * level
    match = re.search(
        rf"^{marks} {re.escape(title)}[ \t]*\n(.*?)(?=^{marks} |\Z)", text, re.M | re.S
    )
    assert match, f"README.md has no {marks} {title!r} section"
    return match.group(1)


def code_blocks(text: str, language: str) -> list[str]:
    return re.findall(rf"^```{language}\n(.*?)^```", text, re.M | re.S)


def test_the_public_names_are_what_the_readme_shows():
    table = section("Public names", 3, section("Python client"))
    shown = re.findall(r"^\|\s*`([A-Za-z_]\w*)`", table, re.M)
    assert shown, "no table rows of `name` in README's ### Public names"
    assert sorted(shown) == sorted(occrisk.__all__)
    assert len(shown) == len(set(shown)), "a name is listed twice"


def test_the_python_client_snippets_run(live_server, monkeypatch, capsys):
    blocks = code_blocks(section("Python client"), "python")
    assert blocks, "no python snippets in README's ## Python client"
    monkeypatch.setenv("OCCRISK_URL", live_server)
    monkeypatch.chdir(ROOT)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out  # the snippets print what they show


def test_the_command_line_snippets_run(live_server, monkeypatch, capsys, tmp_path):
    commands = [
        shlex.split(line, comments=True)
        for block in code_blocks(section("Command line"), "sh")
        for line in block.splitlines()
        if line.startswith(("occrisk assess", "occrisk plot"))
    ]
    assert any(argv[1] == "plot" for argv in commands), "no `occrisk plot` line"
    monkeypatch.setenv("OCCRISK_URL", live_server)
    monkeypatch.chdir(ROOT)
    for argv in commands:
        if ">" in argv:  # a redirection: the command itself is what is documented
            argv = argv[: argv.index(">")]
        if "-o" in argv:  # write the figure to the test's folder, not the repository
            k = argv.index("-o") + 1
            argv[k] = str(tmp_path / argv[k])
        status = cli.main(argv[1:])
        _, err = capsys.readouterr()
        assert status in (0, 1), (argv, err)
    assert (tmp_path / "risk.png").stat().st_size > 10_000


def test_the_ros_snippets_run(monkeypatch, capsys):
    blocks = code_blocks(section("ROS"), "python")
    assert blocks, "no python snippets in README's ## ROS"
    monkeypatch.chdir(ROOT)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {"__name__": "__readme__"})
    assert capsys.readouterr().out


def test_the_plot_in_the_readme_exists():
    image = re.search(r"!\[[^\]]*\]\(([^)]+)\)", section("Plots", 3, section("Command line")))
    assert image, "no image in README's ### Plots"
    assert (ROOT / image.group(1)).stat().st_size > 10_000


@pytest.mark.parametrize("title", ["Python client", "Command line", "ROS"])
def test_the_sections_exist(title):
    assert section(title).strip()
