"""The command line is built from names only: its help loads none of the conversion stack, and the
built-in sources, imported when first used, are what the registry declared of them."""

from __future__ import annotations

import json
import subprocess
import sys

from tactile_data.converters import DECLARED, SOURCES
from tactile_data.registry import Lazy, Registry

HEAVY = ("pandas", "pyarrow", "numpy", "torch", "cv2", "rosbags", "mcap", "rerun", "tqdm")

EVERY_HELP = """
import contextlib, io, json, sys
import tactile_data.cli as cli

parser = cli.build_parser()
commands = parser._subparsers._group_actions[0].choices
texts = [parser.format_help(), *(p.format_help() for p in commands.values())]
for argv in (["--help"], ["convert", "--help"], ["synth", "--help"]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        cli.main(argv)
print(json.dumps({"loaded": sorted(m for m in HEAVY if m in sys.modules), "commands": sorted(commands),
                  "synth": texts[1 + list(commands).index("synth")]}))
"""


def test_every_help_imports_no_heavy_package():
    code = f"HEAVY = {HEAVY!r}\n{EVERY_HELP}"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    answer = json.loads(result.stdout)
    assert answer["loaded"] == []
    assert len(answer["commands"]) == 10
    assert "barrett: ros1, ros2, mcap, csv (default ros1)" in " ".join(answer["synth"].split())  # from the registry


def test_builtin_sources_are_what_the_registry_declared():
    for name, declared in DECLARED.items():
        source = SOURCES[name]
        assert source.SOURCE == name
        assert (source.EXPECTS, source.SYNTH) == (declared.EXPECTS, declared.SYNTH)
        assert declared.load() is source


def test_a_registry_imports_an_entry_when_it_is_first_looked_up():
    registry: Registry[object] = Registry({"dumps": Lazy("json", "dumps"), "json": Lazy("json")})
    assert list(registry) == ["dumps", "json"] and "dumps" in registry and len(registry) == 2
    assert isinstance(registry.peek("dumps"), Lazy)
    assert registry["dumps"] is json.dumps and registry.peek("dumps") is json.dumps
    assert registry["json"] is json
    registry["mine"] = print
    del registry["json"]
    assert dict(registry) == {"dumps": json.dumps, "mine": print}
    later = Registry({"loads": Lazy("json", "loads")})
    later.load_all()
    assert later.peek("loads") is json.loads
