"""Packaging and the command line as a user meets them: missing extras, ``python -m vbi_ros``,
setup.py from another directory, package.xml dependencies, help text for every option, no
Sphinx markup in help, progress bars only on a terminal."""
from __future__ import annotations

import argparse
import ast
import importlib
import io
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

# run a snippet with the modules of one extra made unimportable, as after `pip install .`
_BLOCK = """
import sys
BLOCKED = {blocked!r}
class _NotInstalled:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, _NotInstalled())
"""


def _without(extra_modules, code: str, cwd=REPO) -> subprocess.CompletedProcess:
    src = _BLOCK.format(blocked=sorted(extra_modules)) + code
    return subprocess.run([sys.executable, "-c", src], cwd=cwd, capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("entry,extra", [
    ("from vbi_ros.cli import main; sys.exit(main(['demo']))", "ros"),
    ("from vbi_ros.cli import main; sys.exit(main(['record', '-o', 'x']))", "ros"),
    ("from vbi_ros.entry import detector_node; sys.exit(detector_node())", "ros"),
    ("from vbi_ros.entry import sim_node; sys.exit(sim_node())", "ros"),
    ("from vbi_ros.cli import main; sys.exit(main(['fleet', 'bags/sample_drive', '--references', "
     "'bags/references', '-o', '{out}']))", "fleet"),
])
def test_a_missing_extra_is_one_line_and_exit_2(entry, extra, tmp_path):
    from vbi_ros.extras import FLEET_MODULES, ROS_MODULES
    blocked = ROS_MODULES if extra == "ros" else FLEET_MODULES
    res = _without(blocked, entry.format(out=tmp_path / "out"))
    assert res.returncode == 2, res.stderr[-2000:]
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"install the [{extra}] extra" in lines[0], res.stderr[-2000:]
    assert "Traceback" not in res.stderr


def test_python_m_vbi_ros_runs_the_cli():
    from vbi_ros import __version__
    res = subprocess.run([sys.executable, "-m", "vbi_ros", "--version"], cwd=REPO, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == __version__, res.stderr


def test_setup_py_reads_its_files_relative_to_itself(tmp_path):
    """colcon --symlink-install runs setup.py from its build directory."""
    res = subprocess.run([sys.executable, str(REPO / "setup.py"), "--name", "--long-description"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.splitlines()[0] == "vbi_ros" and "vbi-ros demo" in res.stdout


def _ros_imports() -> set[str]:
    """Top-level ROS packages imported by the node adapters."""
    from vbi_ros.extras import ROS_MODULES
    found = set()
    for path in list((REPO / "vbi_ros" / "ros").glob("*.py")) + list((REPO / "sim_node").glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add(node.module.split(".")[0])
            elif isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
    return found & ROS_MODULES


def test_package_xml_lists_every_runtime_dependency():
    root = ET.parse(REPO / "package.xml").getroot()
    deps = {e.text for e in root if e.tag in ("exec_depend", "depend")}
    text = (REPO / "package.xml").read_text()
    missing_ros = sorted(_ros_imports() - deps)
    assert not missing_ros, f"imported but not in package.xml: {missing_ros}"
    setup_src = (REPO / "setup.py").read_text()
    requires = re.findall(r'^\s+"([A-Za-z0-9_.\-]+)[<>=!\[;]', setup_src.split("install_requires=[")[1].split("]")[0],
                          re.M)
    assert {"numba", "rosbags", "mcap", "matplotlib"} <= set(requires)
    for name in requires:
        key = {"pyyaml": "python3-yaml"}.get(name.lower(), f"python3-{name.lower()}")   # rosdep's names
        assert key in deps or f"'{name}" in text, f"{name}: neither a rosdep key nor in package.xml's pip note"


def _parsers():
    from vbi_ros import cli
    for name, (module_name, _) in cli.COMMANDS.items():
        parser = argparse.ArgumentParser(prog=f"vbi-ros {name}")
        importlib.import_module(module_name).add_arguments(parser)
        yield name, parser


def _walk(parser):
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _walk(sub)


def test_every_option_of_every_command_has_help():
    missing = []
    for name, top in _parsers():
        for parser in _walk(top):
            for action in parser._actions:
                if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
                    continue
                if not (action.help and action.help.strip()) or action.help == argparse.SUPPRESS:
                    missing.append(f"{parser.prog} {'/'.join(action.option_strings) or action.dest}")
    assert not missing, "options without help text: " + ", ".join(missing)


def test_help_has_no_sphinx_markup(capsys):
    from vbi_ros.cli import main
    with pytest.raises(SystemExit):
        main(["--help"])
    texts = [capsys.readouterr().out] + [p.format_help() for _, top in _parsers() for p in _walk(top)]
    for text in texts:
        assert "``" not in text and not re.search(r":(func|class|mod|meth|data):`", text), text[:400]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("tty", [False, True])
def test_progress_bars_redraw_only_on_a_terminal(tty):
    from vbi_ros.commands.sweep import _Progress
    from vbi_ros.fleet.runner import Progress
    a, b = (_Tty(), _Tty()) if tty else (io.StringIO(), io.StringIO())
    fleet = Progress(3, a)
    for _ in range(3):
        fleet.update(True)
    fleet.draw(final=True)
    sweep = _Progress(3, b)
    for _ in range(3):
        sweep.step("cell")
    if tty:
        assert a.getvalue().count("\r") == 4 and b.getvalue().count("\r") == 3
    else:
        assert "\r" not in a.getvalue() and "\r" not in b.getvalue()
        assert a.getvalue().count("\n") == 1 and "3/3 bags" in a.getvalue()   # one final line


@pytest.mark.slow
def test_colcon_symlink_install_builds_the_package(tmp_path):
    import os
    import shutil
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not Path(colcon).exists():
        pytest.skip("colcon not installed (the interfaces extra brings it)")
    env = {**os.environ, "AMENT_PREFIX_PATH": sys.prefix}
    res = subprocess.run([colcon, "--log-base", str(tmp_path / "log"), "build", "--symlink-install",
                          "--base-paths", str(REPO), "--packages-select", "vbi_ros",
                          "--build-base", str(tmp_path / "build"), "--install-base", str(tmp_path / "install")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    inst = tmp_path / "install" / "vbi_ros"
    for exe in ("detector_node", "sim_node", "vbi-ros"):
        assert (inst / "lib" / "vbi_ros" / exe).is_file(), exe
    launch = inst / "share" / "vbi_ros" / "launch" / "demo.launch.py"
    assert launch.is_symlink() and launch.resolve() == (REPO / "launch" / "demo.launch.py").resolve()
    assert (inst / "share" / "vbi_ros" / "package.xml").exists()
    assert (inst / "share" / "ament_index" / "resource_index" / "packages" / "vbi_ros").exists()
