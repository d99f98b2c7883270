"""Type stubs of the extension (issue 17): `python/memmo/_core.pyi` is generated from the module's
own introspection (pyo3's text signatures and docstrings) and must cover every public name, with
the parameters the runtime has. After a change to the Rust API, regenerate it:

    .venv/bin/python tests/python/test_package_stubs.py --write
"""

import ast
import inspect
import sys
from pathlib import Path

import memmo
import memmo._core as core

STUB = Path(memmo.__file__).with_name("_core.pyi")
HEADER = '''"""Type stubs of memmo._core (the Rust extension), generated from its introspection by
tests/python/test_package_stubs.py --write; do not edit by hand. Arrays are numpy float64."""

from typing import Any

'''
KEEP_DUNDERS = {"__len__", "__getitem__", "__iter__", "__next__", "__call__", "__contains__", "__enter__", "__exit__"}


def _public(obj):
    return [n for n in dir(obj) if not n.startswith("_")]


def _doc(obj, indent):
    d = (getattr(obj, "__doc__", None) or "").strip()
    if not d or d.startswith("Create and return a new object"):
        return ""
    d = d.split("\n\n")[0].replace("\\", "\\\\").replace('"""', "'''")
    return f'{indent}"""{d}"""\n'


def _params(sig_text, first=None):
    """A text signature as stub parameters (defaults written `...`)."""
    if not sig_text:
        return ([first] if first else []) + ["*args: Any", "**kwargs: Any"]
    text = sig_text.replace("$self", "self").replace("$type", "cls").replace("$cls", "cls")
    sig = inspect.Signature.from_callable(eval("lambda " + text[1:-1] + ": None", {"__builtins__": {}}, _Defaults()))
    out, star = [], False
    for p in sig.parameters.values():
        if p.kind is p.VAR_POSITIONAL:
            out.append(f"*{p.name}: Any")
            star = True
            continue
        if p.kind is p.VAR_KEYWORD:
            out.append(f"**{p.name}: Any")
            continue
        if p.kind is p.KEYWORD_ONLY and not star:
            out.append("*")
            star = True
        ann = "" if p.name in ("self", "cls") else ": Any"
        out.append(f"{p.name}{ann}" + (" = ..." if p.default is not p.empty else ""))
        if p.kind is p.POSITIONAL_ONLY and (len(out) == len([q for q in sig.parameters.values() if q.kind is q.POSITIONAL_ONLY])):
            out.append("/")
    return out


class _Defaults(dict):
    """Any name in a default value (e.g. ``...`` or an enum) evaluates to itself."""

    def __missing__(self, key):
        return key


def generate() -> str:
    out = [HEADER]
    for name in _public(core):
        obj = getattr(core, name)
        if isinstance(obj, type):
            bases = [b.__name__ for b in obj.__bases__ if b is not object and getattr(core, b.__name__, None) is b]
            out.append(f"class {name}({', '.join(bases)}):\n" if bases else f"class {name}:\n")
            out.append(_doc(obj, "    "))
            init = obj.__text_signature__
            if init is not None:
                out.append(f"    def __init__({', '.join(_params('(' + ('$self, ' if init != '()' else '$self') + init[1:]))}) -> None: ...\n")
            for k, v in sorted(vars(obj).items()):
                if k.startswith("_") and k not in KEEP_DUNDERS:
                    continue
                t = type(v).__name__
                if isinstance(v, staticmethod):
                    v, t = v.__func__, "builtin_function_or_method"
                elif isinstance(v, classmethod):
                    v, t = v.__func__, "classmethod_descriptor"
                if t in ("getset_descriptor", "member_descriptor"):
                    out.append(f"    {k}: Any\n")
                elif t in ("method_descriptor", "wrapper_descriptor"):
                    out.append(f"    def {k}({', '.join(_params(v.__text_signature__, 'self'))}) -> Any:\n")
                    out.append(_doc(v, "        ") or "        ...\n")
                elif t == "classmethod_descriptor":
                    out.append(f"    @classmethod\n    def {k}({', '.join(_params(v.__text_signature__, 'cls'))}) -> Any:\n")
                    out.append(_doc(v, "        ") or "        ...\n")
                elif t == "builtin_function_or_method":
                    out.append(f"    @staticmethod\n    def {k}({', '.join(_params(v.__text_signature__))}) -> Any:\n")
                    out.append(_doc(v, "        ") or "        ...\n")
                elif not callable(v):
                    out.append(f"    {k}: Any\n")
            out.append("    ...\n\n")
        elif callable(obj):
            out.append(f"def {name}({', '.join(_params(obj.__text_signature__))}) -> Any:\n")
            out.append(_doc(obj, "    ") or "    ...\n")
            out.append("\n")
        else:
            out.append(f"{name}: {type(obj).__name__}\n\n")
    out.append("__version__: str\n")
    return "".join(out)


def _stub_tree():
    return ast.parse(STUB.read_text())


def test_stubs_and_py_typed_are_shipped():
    assert STUB.is_file(), f"missing {STUB}: run {__file__} --write"
    assert STUB.with_name("py.typed").is_file()


def test_the_stub_covers_every_public_name_of_the_extension():
    tree = _stub_tree()
    top = {n.name: n for n in tree.body if isinstance(n, (ast.ClassDef, ast.FunctionDef))}
    top |= {n.target.id: n for n in tree.body if isinstance(n, ast.AnnAssign)}
    missing = [n for n in _public(core) if n not in top]
    assert not missing, f"not in _core.pyi: {missing} (regenerate: {__file__} --write)"
    for name in _public(core):
        obj = getattr(core, name)
        if not isinstance(obj, type):
            continue
        members = {m.name if isinstance(m, ast.FunctionDef) else m.target.id for m in top[name].body
                   if isinstance(m, (ast.FunctionDef, ast.AnnAssign))}
        runtime = {k for k in vars(obj) if not k.startswith("_")}
        assert runtime <= members, f"{name}: {sorted(runtime - members)} not in the stub (regenerate: {__file__} --write)"


def test_the_stub_signatures_are_the_runtime_ones():
    """Each stub function takes the parameters (names, order) that pyo3 reports."""
    tree = _stub_tree()
    checked = 0
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            rt = inspect.signature(getattr(core, node.name))
            assert [a.arg for a in node.args.posonlyargs + node.args.args + node.args.kwonlyargs] == \
                [p.name for p in rt.parameters.values() if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)], node.name
            checked += 1
        elif isinstance(node, ast.ClassDef):
            cls = getattr(core, node.name)
            for m in node.body:
                if isinstance(m, ast.FunctionDef) and m.name != "__init__" and m.name in vars(cls):
                    sig = getattr(vars(cls)[m.name], "__text_signature__", None)
                    if sig:
                        want = [p.strip().split("=")[0].lstrip("*$") for p in sig[1:-1].split(",") if p.strip() and p.strip() not in ("/", "*")]
                        got = [a.arg for a in m.args.posonlyargs + m.args.args + m.args.kwonlyargs]
                        got += [a.arg for a in (m.args.vararg, m.args.kwarg) if a is not None]
                        want = ["self" if w in ("self",) else ("cls" if w in ("type", "cls") else w) for w in want]
                        assert got == want, f"{node.name}.{m.name}: stub {got}, runtime {want}"
                        checked += 1
    assert checked > 100


if __name__ == "__main__":
    if sys.argv[1:] == ["--write"]:
        STUB.write_text(generate())
        STUB.with_name("py.typed").touch()
        print(f"wrote {STUB}")
    else:
        print(generate())
