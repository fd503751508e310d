"""package.xml declares what the code imports, so that `rosdep install` brings what the package needs.

Every top-level module imported (anywhere, functions included) by a .py file under cugro_ros/ and
launch/ maps, through ROSDEP_KEYS below, to the rosdep key that provides it, and that key must be an
<exec_depend> (or <depend>) of package.xml. A module rosdistro has no key for is in PIP_ONLY instead,
pinned in requirements.txt and named in a package.xml comment. A module imported only under
`try: ... except ImportError` is an optional dependency: listed in OPTIONAL, named in a package.xml
comment. The other way round, an <exec_depend> that no import needs fails, unless ALLOWED_UNUSED says
why it is there. test/ is checked the same way against <test_depend>. The keys were checked in
ros/rosdistro rosdep/python.yaml and rosdep/base.yaml; the ROS 2 keys are Jazzy package names.
"""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OWN_PACKAGE = "cugro_ros"
SOURCE_DIRS = ("cugro_ros", "launch")
TEST_DIRS = ("test",)

# Imported module -> its rosdep key.
ROSDEP_KEYS: dict[str, str] = {
    # ROS 2 Jazzy packages: the key is the package name.
    "rclpy": "rclpy",
    "rcl_interfaces": "rcl_interfaces",
    "std_msgs": "std_msgs",
    "std_srvs": "std_srvs",
    "diagnostic_msgs": "diagnostic_msgs",
    "rosgraph_msgs": "rosgraph_msgs",
    "geometry_msgs": "geometry_msgs",
    "nav_msgs": "nav_msgs",
    "sensor_msgs": "sensor_msgs",
    "ament_index_python": "ament_index_python",
    "launch": "launch",
    "launch_ros": "launch_ros",
    # rosdep/python.yaml
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "tqdm": "python3-tqdm",
    "matplotlib": "python3-matplotlib",
    "torch": "python3-pytorch-pip",
    "setuptools": "python3-setuptools",
}
# Imported only by the tests -> its rosdep key (declared as <test_depend>).
TEST_ROSDEP_KEYS: dict[str, str] = {
    "pytest": "python3-pytest",
}
# ROS packages whose command-line tools the tests run (`ros2 launch`, `ros2 run`, `ros2 topic`, ...;
# test/ros_tools.py): declared as <test_depend>, though no test imports them. Key -> the command.
TEST_TOOLS: dict[str, str] = {
    "ros2cli": "ros2", "ros2pkg": "ros2 pkg", "ros2run": "ros2 run", "ros2node": "ros2 node",
    "ros2topic": "ros2 topic", "ros2param": "ros2 param", "ros2service": "ros2 service",
    "ros2launch": "ros2 launch",
}
# Imported, but rosdistro has no rosdep key: module -> the pip distribution pinned for it.
PIP_ONLY: dict[str, str] = {
    "mujoco": "mujoco",
    "gymnasium": "gymnasium",
    "mcap": "mcap",
    "zstandard": "zstandard",
    "lz4": "lz4",
    "tensorboard": "tensorboard",   # imported through torch.utils.tensorboard (core/metrics.py); tests read it
    "rosbags": "rosbags",           # core/bridge: reading bags, the message definitions a mapping is checked against
}
TEST_PIP_ONLY: dict[str, str] = {
    "mcap_ros2": "mcap-ros2-support",
}
# Optional dependencies: modules imported only under `try: ... except ImportError` (the feature that needs
# them says how to install them). Not <exec_depend>s; package.xml names them in a comment.
OPTIONAL: dict[str, str] = {
    "minari": "`cugro dataset export --format minari` (cugro_ros/core/data/minari_export.py); no rosdep key",
    "h5py": "minari's HDF5 storage, imported with minari (key python3-h5py)",
}
# <exec_depend>s no import needs, on purpose, each with its reason (e.g. a message package used only
# through a launch file). None today.
ALLOWED_UNUSED: dict[str, str] = {}

EXEC_TAGS = ("depend", "exec_depend")
TEST_TAGS = ("depend", "exec_depend", "test_depend")
DEV_ONLY = ("pytest", "ruff", "import-linter", "colcon-common-extensions", "mcap-ros2-support")


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(t, ast.Name) and t.id in ("ImportError", "ModuleNotFoundError") for t in types)


def _statements(node: ast.AST):
    """Every statement under node (imports are statements: expressions need no visit)."""
    for field in ("body", "orelse", "finalbody", "handlers", "cases"):
        for child in getattr(node, field, None) or ():
            if isinstance(child, ast.stmt):
                yield child
            yield from _statements(child)


def _file_imports(path: Path) -> tuple[frozenset[str], frozenset[str]]:
    """(top-level modules imported outside a `try: ... except ImportError`, those imported inside one)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    guarded: set[int] = set()
    required, optional = set(), set()
    for node in _statements(tree):
        if isinstance(node, ast.Try | ast.TryStar) and any(_catches_import_error(h) for h in node.handlers):
            guarded.update(id(n) for stmt in node.body for n in (stmt, *_statements(stmt)))
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        (optional if id(node) in guarded else required).update(name.split(".")[0] for name in names)
    return frozenset(required), frozenset(optional)


def imported_modules(root: Path, dirs: tuple[str, ...], *, local: frozenset[str] = frozenset(),
                     optional: bool = False) -> dict[str, set[str]]:
    """Top-level third-party/ROS module -> the files (relative to root) importing it, for every .py under dirs.

    Skipped: the standard library, cugro_ros itself, relative imports (`from . import x`), and `local`.
    optional=False: the modules imported at least once outside a `try: ... except ImportError`;
    optional=True: the others (imported only that way).
    """
    required: dict[str, set[str]] = {}
    guarded_only: dict[str, set[str]] = {}
    for d in dirs:
        for path in sorted((root / d).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            rel = path.relative_to(root).as_posix()
            for found, names in zip((required, guarded_only), _file_imports(path), strict=True):
                for top in names:
                    if top not in sys.stdlib_module_names and top != OWN_PACKAGE and top not in local:
                        found.setdefault(top, set()).add(rel)
    if optional:
        return {m: f for m, f in guarded_only.items() if m not in required}
    return required


def declared_keys(package_xml: Path) -> dict[str, set[str]]:
    """Dependency tag -> the keys package.xml declares with it."""
    keys: dict[str, set[str]] = {}
    for element in ET.parse(package_xml).getroot():
        if isinstance(element.tag, str) and element.tag.endswith("depend") and element.text:
            keys.setdefault(element.tag, set()).add(element.text.strip())
    return keys


def _local_test_modules(root: Path, dirs: tuple[str, ...]) -> frozenset[str]:
    names = set()
    for d in dirs:
        for path in (root / d).iterdir():
            if path.suffix == ".py" or (path / "__init__.py").is_file():
                names.add(path.stem if path.suffix == ".py" else path.name)
    return frozenset(names)


def _where(files: set[str]) -> str:
    files = sorted(files)
    return ", ".join(files[:3]) + (f" and {len(files) - 3} more" if len(files) > 3 else "")


def _check(imports, table, pip_only, declared, tags, table_name):
    problems, needed = [], set()
    for module, files in sorted(imports.items()):
        if module in pip_only:
            continue
        key = table.get(module)
        if key is None:
            problems.append(f"{module}: imported by {_where(files)}, but {table_name} in test/test_package_xml.py "
                            f"has no rosdep key for it (find it in ros/rosdistro rosdep/python.yaml or base.yaml; "
                            f"if there is none, add it to the pip-only table and document it in package.xml)")
            continue
        needed.add(key)
        if not any(key in declared.get(tag, set()) for tag in tags):
            problems.append(f"{module}: imported by {_where(files)}, needs <{tags[-1]}>{key}</{tags[-1]}> "
                            f"in package.xml")
    return problems, needed


def dependency_problems(root: Path, *, source_dirs: tuple[str, ...] = SOURCE_DIRS,
                        test_dirs: tuple[str, ...] = TEST_DIRS, keys: dict[str, str] = ROSDEP_KEYS,
                        test_keys: dict[str, str] = TEST_ROSDEP_KEYS, pip_only: dict[str, str] = PIP_ONLY,
                        test_pip_only: dict[str, str] = TEST_PIP_ONLY,
                        optional: dict[str, str] = OPTIONAL,
                        allowed_unused: dict[str, str] = ALLOWED_UNUSED,
                        test_tools: dict[str, str] = TEST_TOOLS) -> list[str]:
    """What package.xml under root gets wrong about the imports of the package tree under root."""
    declared = declared_keys(root / "package.xml")
    runtime = imported_modules(root, source_dirs)
    problems, needed = _check(runtime, keys, pip_only, declared, EXEC_TAGS, "ROSDEP_KEYS")
    for module, files in sorted(imported_modules(root, source_dirs, optional=True).items()):
        if module in keys:
            needed.add(keys[module])  # an optional module's key may be declared, but need not be
        if module not in optional:
            problems.append(f"{module}: imported by {_where(files)} under `try: ... except ImportError`, an optional "
                            f"dependency: add it to OPTIONAL in test/test_package_xml.py and name it in a "
                            f"package.xml comment (or import it unguarded and declare its key)")
    for tag in EXEC_TAGS:
        for key in sorted(declared.get(tag, set()) - needed - set(allowed_unused)):
            problems.append(f"<{tag}>{key}</{tag}> in package.xml: no module imported under "
                            f"{' or '.join(d + '/' for d in source_dirs)} needs it (remove it, or add it to "
                            f"ALLOWED_UNUSED with the reason)")
    if test_dirs:
        tests = imported_modules(root, test_dirs, local=_local_test_modules(root, test_dirs))
        tests = {m: f for m, f in tests.items() if m not in runtime}  # those are <exec_depend>s already
        test_problems, test_needed = _check(tests, test_keys, {**pip_only, **test_pip_only}, declared, TEST_TAGS,
                                            "TEST_ROSDEP_KEYS")
        problems += test_problems
        for key in sorted(declared.get("test_depend", set()) - test_needed - set(test_tools)):
            problems.append(f"<test_depend>{key}</test_depend> in package.xml: no test imports a module that needs it")
        for key, command in sorted(test_tools.items()):
            if not any(key in declared.get(tag, set()) for tag in TEST_TAGS):
                problems.append(f"{key}: the tests run `{command}`: declare <test_depend>{key}</test_depend>")
    return problems


def _pins(requirements: Path) -> dict[str, str]:
    """Normalized distribution name -> version, for the `name==version` lines of a requirements file."""
    pins = {}
    for line in requirements.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?\s*==\s*([^\s#;]+)", line)
        if m:
            pins[re.sub(r"[-_.]+", "-", m.group(1)).lower()] = m.group(3)
    return pins


def _xml_comments(package_xml: Path) -> str:
    return "\n".join(re.findall(r"<!--(.*?)-->", package_xml.read_text(encoding="utf-8"), flags=re.DOTALL))


# --- the repository -------------------------------------------------------------------------------------------


def test_package_xml_declares_every_import_and_nothing_else():
    problems = dependency_problems(ROOT)
    assert not problems, "package.xml and the imports disagree:\n  " + "\n  ".join(problems)


def test_setup_py_build_tool_is_a_buildtool_depend():
    setup_imports = set()
    for node in ast.walk(ast.parse((ROOT / "setup.py").read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            setup_imports.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            setup_imports.add(node.module.split(".")[0])
    buildtool = declared_keys(ROOT / "package.xml").get("buildtool_depend", set())
    for module in sorted(setup_imports - set(sys.stdlib_module_names)):
        key = ROSDEP_KEYS.get(module)
        assert key in buildtool, f"{module}: imported by setup.py, needs <buildtool_depend>{key}</buildtool_depend>"


def test_pip_only_modules_are_pinned_and_documented():
    comments = _xml_comments(ROOT / "package.xml")
    runtime_pins, dev_pins = _pins(ROOT / "requirements.txt"), _pins(ROOT / "requirements-dev.txt")
    for table, pins, file in ((PIP_ONLY, runtime_pins, "requirements.txt"),
                              (TEST_PIP_ONLY, dev_pins, "requirements-dev.txt")):
        for module, distribution in table.items():
            assert distribution in pins, f"{module}: no rosdep key, so {file} must pin {distribution}==<version>"
            assert re.search(rf"\b{re.escape(module)}\b", comments), \
                f"{module}: no rosdep key; package.xml must say in a comment that it comes from pip"
            assert module not in ROSDEP_KEYS and module not in TEST_ROSDEP_KEYS, module
    for module in OPTIONAL:
        assert re.search(rf"\b{re.escape(module)}\b", comments), \
            f"{module}: an optional dependency; package.xml must name it in a comment"


def test_requirements_txt_is_runtime_only():
    runtime_pins, dev_pins = _pins(ROOT / "requirements.txt"), _pins(ROOT / "requirements-dev.txt")
    for distribution in DEV_ONLY:
        assert distribution not in runtime_pins, \
            f"{distribution} is a dev/test tool: requirements-dev.txt, not requirements.txt"
        assert distribution in dev_pins, f"requirements-dev.txt must pin {distribution}"
    assert not set(runtime_pins) & set(dev_pins), "a distribution is pinned in both requirements files"


# --- the checker itself, on a package tree of its own ---------------------------------------------------------


def _tree(tmp_path: Path, package_xml_body: str, files: dict[str, str]) -> Path:
    (tmp_path / "package.xml").write_text(
        f'<?xml version="1.0"?>\n<package format="3"><name>cugro_ros</name>{package_xml_body}</package>\n')
    for rel, text in {"cugro_ros/__init__.py": "", "test/helpers.py": "", **files}.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(text)
    (tmp_path / "launch").mkdir(exist_ok=True)
    return tmp_path


SMALL_KEYS = {"numpy": "python3-numpy", "rclpy": "rclpy"}


@pytest.fixture
def clean_tree(tmp_path):
    return _tree(tmp_path, "<exec_depend>python3-numpy</exec_depend><depend>rclpy</depend>"
                           "<test_depend>python3-pytest</test_depend>", {
        "cugro_ros/a.py": "from __future__ import annotations\nimport os\nimport numpy as np\nfrom . import b\n"
                          "from .b import c\nfrom cugro_ros.core import x\n",
        "cugro_ros/sub/b.py": "def f():\n    from rclpy.node import Node\n    import xml.etree.ElementTree\n",
        "test/test_a.py": "import pytest\nimport helpers\nimport numpy\n",
    })


def _problems(root, **kw):
    kw = {"keys": SMALL_KEYS, "pip_only": {}, "test_pip_only": {}, "optional": {}, "test_tools": {}, **kw}
    return dependency_problems(root, **kw)


def test_checker_passes_a_consistent_tree(clean_tree):
    assert _problems(clean_tree) == []
    assert set(imported_modules(clean_tree, SOURCE_DIRS)) == {"numpy", "rclpy"}


def test_checker_names_an_import_missing_from_the_table(clean_tree):
    (clean_tree / "launch" / "demo.launch.py").write_text("import frobnicate.sub\n")
    problems = _problems(clean_tree)
    assert len(problems) == 1 and problems[0].startswith("frobnicate: imported by launch/demo.launch.py"), problems


def test_checker_names_an_undeclared_key(clean_tree):
    (clean_tree / "cugro_ros" / "c.py").write_text("import lz4.frame\n")
    problems = _problems(clean_tree, keys={**SMALL_KEYS, "lz4": "python3-lz4"})
    assert problems == ["lz4: imported by cugro_ros/c.py, needs <exec_depend>python3-lz4</exec_depend> "
                        "in package.xml"], problems
    # a pip-only module is not asked for a key
    assert _problems(clean_tree, pip_only={"lz4": "lz4"}) == []


def test_checker_names_an_unused_exec_depend(clean_tree):
    xml = (clean_tree / "package.xml").read_text().replace("</name>", "</name><exec_depend>sensor_msgs</exec_depend>")
    (clean_tree / "package.xml").write_text(xml)
    problems = _problems(clean_tree)
    assert len(problems) == 1 and problems[0].startswith("<exec_depend>sensor_msgs</exec_depend>"), problems
    assert _problems(clean_tree, allowed_unused={"sensor_msgs": "used by a launch file"}) == []


def test_checker_checks_test_imports_against_test_depend(clean_tree):
    (clean_tree / "test" / "test_b.py").write_text("import hypothesis\n")
    problems = _problems(clean_tree)
    assert len(problems) == 1 and problems[0].startswith("hypothesis: imported by test/test_b.py"), problems
    problems = _problems(clean_tree, test_keys={"pytest": "python3-pytest", "hypothesis": "python3-hypothesis"})
    assert problems == ["hypothesis: imported by test/test_b.py, needs <test_depend>python3-hypothesis</test_depend> "
                        "in package.xml"], problems


def test_checker_names_an_unlisted_optional_import(clean_tree):
    (clean_tree / "cugro_ros" / "d.py").write_text(
        "def f():\n    try:\n        import frobnicate\n    except (ValueError, ImportError):\n        return None\n")
    problems = _problems(clean_tree)
    assert len(problems) == 1 and problems[0].startswith(
        "frobnicate: imported by cugro_ros/d.py under `try: ... except ImportError`"), problems
    assert _problems(clean_tree, optional={"frobnicate": "an optional extra"}) == []
    # imported unguarded somewhere else too: a required dependency again
    (clean_tree / "cugro_ros" / "e.py").write_text("import frobnicate\n")
    problems = _problems(clean_tree, optional={"frobnicate": "an optional extra"})
    assert len(problems) == 1 and problems[0].startswith("frobnicate: imported by cugro_ros/e.py, but"), problems


def test_checker_names_a_command_line_tool_the_tests_run_but_package_xml_lacks(clean_tree):
    problems = _problems(clean_tree, test_tools={"ros2run": "ros2 run"})
    assert problems == ["ros2run: the tests run `ros2 run`: declare <test_depend>ros2run</test_depend>"], problems
