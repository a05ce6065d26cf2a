"""Nothing read from a bag, a topic or a checkpoint is ever executed or unpickled: an AST check
over every mce_irl_ros/**.py so that it cannot regress.

Refused anywhere in the package:

* importing pickle-like modules (pickle, _pickle, cPickle, marshal, shelve, dill, cloudpickle,
  joblib, jsonpickle);
* calling eval / exec / compile / __import__, os.system, os.popen, subprocess with shell=True;
* torch.load without ``weights_only=True``, torch.jit.load, numpy.load with
  ``allow_pickle=True`` (or not a literal False), pandas.read_pickle;
* yaml.load / load_all without a Safe loader, yaml.unsafe_load / full_load / unsafe_load_all;
* importlib.import_module outside the two validated ``<pkg>.msg`` imports (message types
  named in bags / parameters are checked against ``pkg/msg/Type`` first) and the lazy imports
  of the package's own modules named in constant tables (core's and tasks' lazy names, the task
  registry's built-in modules, the algorithm registry's ``module:attr`` references).
"""
from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[2] / "mce_irl_ros"

BANNED_MODULES = {"pickle", "_pickle", "cPickle", "marshal", "shelve", "dill", "cloudpickle",
                  "joblib", "jsonpickle"}
BANNED_CALLS = {"eval", "exec", "compile", "__import__", "os.system", "os.popen",
                "torch.jit.load", "pandas.read_pickle", "yaml.unsafe_load", "yaml.full_load",
                "yaml.unsafe_load_all", "yaml.full_load_all"}
#: (file relative to the package, enclosing function) allowed to call importlib.import_module:
#: the one ``<pkg>.msg`` import of validated type names, and the lazy imports of the package's
#: own modules (names from constant tables in the same file)
IMPORT_MODULE_ALLOWED = {("io/bag/msgtypes.py", "import_message"),
                         ("core/__init__.py", "__getattr__"), ("tasks/__init__.py", "__getattr__"),
                         ("tasks/registry.py", "_load"), ("learning/registry.py", "_resolve"),
                         ("nodes/_entry.py", "_enter")}


def _dotted(node: ast.AST, aliases: dict[str, str]) -> str:
    parts: list[str] = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if not isinstance(node, ast.Name):
        return ""
    parts.append(aliases.get(node.id, node.id))
    return ".".join(reversed(parts))


def _kw(call: ast.Call, name: str):
    for k in call.keywords:
        if k.arg == name:
            return k.value
    return None


def _is_const(node, value) -> bool:
    return isinstance(node, ast.Constant) and node.value is value


def problems_in(path: Path, root: Path = PKG) -> list[str]:
    rel = path.relative_to(root).as_posix()
    tree = ast.parse(path.read_text(), filename=str(path))
    aliases: dict[str, str] = {}
    out: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                aliases[a.asname or a.name.split(".")[0]] = a.name if a.asname else \
                    a.name.split(".")[0]
                if a.name.split(".")[0] in BANNED_MODULES:
                    out.append(f"{rel}:{node.lineno}: imports {a.name}")
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.split(".")[0] in BANNED_MODULES:
                out.append(f"{rel}:{node.lineno}: imports from {node.module}")
            for a in node.names:
                aliases[a.asname or a.name] = f"{node.module}.{a.name}"
    funcs: dict[int, str] = {}
    for f in ast.walk(tree):
        if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for n in ast.walk(f):
                funcs.setdefault(id(n), f.name)  # outermost wins: walk order is outer first
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = _dotted(node.func, aliases)
        where = f"{rel}:{node.lineno}: {name}(...)"
        if name in BANNED_CALLS:
            out.append(f"{where} is not allowed")
        elif name == "torch.load" and not _is_const(_kw(node, "weights_only"), True):
            out.append(f"{where} without weights_only=True")
        elif name == "numpy.load" and _kw(node, "allow_pickle") is not None and \
                not _is_const(_kw(node, "allow_pickle"), False):
            out.append(f"{where} with allow_pickle not False")
        elif name in ("yaml.load", "yaml.load_all"):
            loader = _kw(node, "Loader") or (node.args[1] if len(node.args) > 1 else None)
            if loader is None or "Safe" not in _dotted(loader, aliases):
                out.append(f"{where} without a Safe loader")
        elif name.startswith("subprocess.") and _is_const(_kw(node, "shell"), True):
            out.append(f"{where} with shell=True")
        elif name == "importlib.import_module" and \
                (rel, funcs.get(id(node), "")) not in IMPORT_MODULE_ALLOWED:
            out.append(f"{where} outside the validated message-type imports")
    return out


def test_package_never_unpickles_or_evaluates_data():
    files = sorted(PKG.rglob("*.py"))
    assert len(files) > 20
    problems = [p for f in files for p in problems_in(f)]
    assert not problems, "\n".join(problems)


def test_the_checker_catches_each_pattern(tmp_path):
    bad = tmp_path / "mce_irl_ros"
    bad.mkdir()
    (bad / "m.py").write_text(
        "import pickle\nimport numpy as np\nimport torch, yaml, importlib, subprocess\n"
        "from torch import load as tl\n"
        "def f(p):\n"
        "    eval('1'); exec('x=1')\n"
        "    torch.load(p); tl(p); torch.load(p, weights_only=True)\n"
        "    np.load(p, allow_pickle=True); np.load(p)\n"
        "    yaml.load(p); yaml.load(p, Loader=yaml.SafeLoader); yaml.unsafe_load(p)\n"
        "    importlib.import_module(p)\n"
        "    subprocess.run(p, shell=True)\n")
    found = problems_in(bad / "m.py", bad)
    text = "\n".join(found)
    for what in ("imports pickle", "eval(...)", "exec(...)", "m.py:7: torch.load(...) without",
                 "numpy.load(...) with allow_pickle", "yaml.load(...) without a Safe",
                 "yaml.unsafe_load", "importlib.import_module(...) outside", "shell=True"):
        assert what in text, (what, text)
    assert sum("torch.load" in p for p in found) == 2, found       # weights_only=True is fine
    assert sum("yaml.load(" in p for p in found) == 1, found        # SafeLoader is fine
    assert sum("numpy.load" in p for p in found) == 1, found        # default allow_pickle=False
