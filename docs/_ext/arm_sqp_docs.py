"""Sphinx extension of the arm_sqp docs.

* ``.. api-package:: arm_sqp.ocp`` writes a package's reference page from its ``__all__``: the
  package docstring, a summary table, each object documented by autodoc, then every submodule's
  docstring (so that ``:mod:`` references to submodules resolve).  An object exported by more
  than one public package is documented once, by the most specific one (``arm_sqp.Arm`` is
  documented as ``arm_sqp.model.Arm``); the others list it with a link.
* ``.. cli-help::`` prints the ``--help`` of ``arm-sqp`` and of each of its commands, taken from
  the argparse parser itself.
* A ``missing-reference`` handler resolves a reference by any import path of an object that
  exists (``arm_sqp.Arm``, ``arm_sqp.ocp.terms.KeepOutSphere``, a name imported into the
  module the docstring is in) to the place where it is documented, or, for an object without
  an entry of its own (a private helper, an instance attribute), to the nearest documented
  object containing it.  A reference to something that does not exist is left to Sphinx,
  which warns (and ``-W`` fails the build).
* Constants re-exported by a package get the docstring written beside their assignment in the
  module that defines them.
"""

from __future__ import annotations

import ast
import builtins
import functools
import importlib
import importlib.util
import inspect
import os
import pkgutil
import re
import textwrap
import typing
from types import ModuleType

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx import addnodes
from sphinx.pycode import ModuleAnalyzer
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import make_refnode, nested_parse_with_titles

logger = logging.getLogger(__name__)

ROOT = "arm_sqp"
KIND_ROLE = {"class": "class", "exception": "exc", "function": "func", "data": "data"}
KIND_DIRECTIVE = {
    "class": "autoclass",
    "exception": "autoexception",
    "function": "autofunction",
    "data": "autodata",
}
KIND_TITLE = {
    "class": "Classes",
    "exception": "Exceptions",
    "function": "Functions",
    "data": "Constants",
}


# -- what a public package exports ------------------------------------------------------------
def _import(name: str) -> ModuleType:
    if "__main__" in name.split("."):  # importing arm_sqp.__main__ runs the command line
        raise ImportError(name)
    return importlib.import_module(name)


def _kind(obj: object) -> str:
    if inspect.isclass(obj):
        return "exception" if issubclass(obj, BaseException) else "class"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "function"
    return "data"


def _exports(modname: str) -> list[str]:
    module = _import(modname)
    names = getattr(module, "__all__", None)
    if names is None:  # a module without __all__: what it defines, and documented constants
        documented = ModuleAnalyzer.for_module(modname).find_attr_docs()
        names = [
            n
            for n, o in vars(module).items()
            if not n.startswith("_")
            and (
                ((inspect.isclass(o) or inspect.isfunction(o)) and o.__module__ == modname)
                or ("", n) in documented
            )
        ]
    return [n for n in names if not n.startswith("__")]


@functools.cache
def _home_pages(pages: tuple[str, ...]) -> dict[int, str]:
    """id(object) -> the most specific public page (package or module) exporting it."""
    home: dict[int, str] = {}
    for page in sorted(pages, key=lambda p: p.count(".")):  # deeper pages overwrite
        module = _import(page)
        for name in _exports(page):
            obj = getattr(module, name)
            if _kind(obj) != "data" or not isinstance(obj, int | float | str | bool):
                home[id(obj)] = page
    return home


@functools.cache
def _module_tree(modname: str) -> ast.Module | None:
    try:
        spec = importlib.util.find_spec(modname)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    with open(spec.origin, encoding="utf-8") as f:
        return ast.parse(f.read())


def _bound_by_import(modname: str, name: str) -> str | None:
    """The full dotted path that an import statement of module ``modname`` binds to ``name``
    (also under ``if TYPE_CHECKING:``), or None."""
    return _imports(modname).get(name)


@functools.cache
def _imports(modname: str) -> dict[str, str]:
    """name -> full dotted path, for every name that an import statement of ``modname``
    binds."""
    tree = _module_tree(modname)
    if tree is None:
        return {}
    package = modname if _is_package(modname) else modname.rpartition(".")[0]
    bound: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            for alias in node.names:
                bound.setdefault(alias.asname or alias.name, f"{base}.{alias.name}")
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname:
                    bound.setdefault(alias.asname, alias.name)
                else:
                    top = alias.name.split(".")[0]
                    bound.setdefault(top, top)
    return bound


@functools.cache
def _is_package(modname: str) -> bool:
    try:
        spec = importlib.util.find_spec(modname)
    except (ImportError, ValueError):
        return False
    return bool(spec and spec.submodule_search_locations)


def _defining_module(modname: str, name: str) -> str:
    """The module whose source assigns the module-level ``name`` that ``modname`` exports."""
    for _ in range(10):
        path = _bound_by_import(modname, name)
        if path is None or not path.startswith(ROOT + "."):
            return modname
        modname = path.rpartition(".")[0]
    return modname


def _attribute_doc(modname: str, name: str) -> list[str]:
    defining = _defining_module(modname, name)
    try:
        docs = ModuleAnalyzer.for_module(defining).find_attr_docs()
    except Exception:  # noqa: BLE001 - no source: no docstring
        return []
    return list(docs.get(("", name), []))


_ROLE = re.compile(r":(?:py:)?[a-z]+:`(~?)([^`<]*?)\s*(?:<([^>`]+)>)?`")


def _unlinked(match: re.Match) -> str:
    short, text, target = match.groups()
    if target:  # :role:`title <target>`
        return text
    text = text.lstrip(".!")
    return f"``{text.rpartition('.')[2] if short else text}``"


def _summary(obj: object, modname: str, name: str) -> str:
    """The docstring's first paragraph on one line, cross-references as plain literals: a
    relative reference (``:meth:`residual```) means something only beside its object."""
    doc = inspect.getdoc(obj) if _kind(obj) != "data" else "\n".join(_attribute_doc(modname, name))
    first = (doc or "").strip().split("\n\n")[0]
    return _ROLE.sub(_unlinked, " ".join(first.split()))


def _submodules(modname: str) -> list[str]:
    module = _import(modname)
    return sorted(
        f"{modname}.{info.name}"
        for info in pkgutil.iter_modules(module.__path__)
        if not info.ispkg and info.name != "__main__"
    )


class APIPackage(SphinxDirective):
    """The reference page of one public package (see the module docstring)."""

    required_arguments = 1
    has_content = False
    option_spec = {"no-modules": directives.flag}

    def run(self) -> list[nodes.Node]:
        modname = self.arguments[0]
        pages = tuple(self.config.arm_sqp_api_pages)
        home = _home_pages(pages)
        module = _import(modname)
        self.env.note_dependency(module.__file__)
        self.env.note_dependency(__file__)  # this extension writes the page
        ours: dict[str, list[str]] = {kind: [] for kind in KIND_TITLE}
        elsewhere: list[tuple[str, str]] = []
        for name in _exports(modname):
            obj = getattr(module, name)
            page = home.get(id(obj), modname)
            if page == modname:
                ours[_kind(obj)].append(name)
            else:
                elsewhere.append((name, f"{page}.{name}"))
        lines = [f".. automodule:: {modname}", "   :no-members:", ""]
        if elsewhere:
            lines += self._elsewhere_table(module, elsewhere)
        for kind, names in ours.items():
            if names:
                lines += self._section(module, modname, kind, names)
        if _is_package(modname) and "no-modules" not in self.options:
            lines += self._modules(modname)
        return self._parse(lines)

    def _elsewhere_table(self, module, entries) -> list[str]:
        lines = [
            "The package re-exports these names; each is documented where its subpackage is:",
            "",
            ".. list-table::",
            "   :header-rows: 0",
            "   :widths: auto",
            "",
        ]
        for name, target in entries:
            obj = getattr(module, name)
            role = KIND_ROLE[_kind(obj)]
            page, _, attr = target.rpartition(".")
            lines += [
                f"   * - ``{module.__name__}.{name}``",
                f"     - :{role}:`{target}`",
                f"     - {_summary(obj, page, attr) or ' '}",
            ]
        return [*lines, ""]

    def _section(self, module, modname, kind, names) -> list[str]:
        title = KIND_TITLE[kind]
        lines = [title, "-" * len(title), "", ".. list-table::", "   :widths: auto", ""]
        for name in names:
            obj = getattr(module, name)
            lines += [
                f"   * - :{KIND_ROLE[kind]}:`~{modname}.{name}`",
                f"     - {_summary(obj, modname, name) or ' '}",
            ]
        lines.append("")
        for name in names:
            obj = getattr(module, name)
            lines.append(f".. {KIND_DIRECTIVE[kind]}:: {modname}.{name}")
            if kind in ("class", "exception"):
                lines.append("   :members:")
                if obj.__bases__ != (object,):  # "Bases: object" says nothing
                    lines.append("   :show-inheritance:")
            elif kind == "data" and len(repr(obj)) > 120:
                lines.append("   :no-value:")
            lines.append("")
        return lines

    def _modules(self, modname) -> list[str]:
        pages = set(self.config.arm_sqp_api_pages)
        subs = [sub for sub in _submodules(modname) if sub not in pages]
        if not subs:
            return []
        lines = [
            "Modules",
            "-------",
            "",
            "What each module of the package holds (its objects are documented above when"
            " the package exports them).",
            "",
        ]
        module = _import(modname)
        for sub in subs:
            title = f"``{sub}``"
            lines += [title, "~" * len(title), "", f".. automodule:: {sub}", "   :no-members:"]
            holder = vars(module).get(sub.rpartition(".")[2])
            if holder is not None and not inspect.ismodule(holder):
                # the package exports an object of the module's name (arm_sqp.qp.stage_layout
                # is a function): that object holds the name
                lines.append("   :no-index:")
            lines.append("")
        return lines

    def _parse(self, lines: list[str]) -> list[nodes.Node]:
        node = nodes.section()
        node.document = self.state.document
        source = self.get_source_info()[0]
        content = StringList(lines, source=f"{source} (api-package {self.arguments[0]})")
        nested_parse_with_titles(self.state, content, node)
        return node.children


# -- the command line's --help ----------------------------------------------------------------
# Run in a fresh interpreter: autodoc rewrites signatures of the objects it documents
# (autodoc_preserve_defaults), and the parser reads its defaults from those signatures.
_HELP_SCRIPT = """
import argparse, json, sys
from arm_sqp.cli.app import build_parser
parser = build_parser()
out = {"": parser.format_help()}
for action in parser._actions:  # argparse keeps its sub-parsers only here
    if isinstance(action, argparse._SubParsersAction):
        out.update({name: sub.format_help() for name, sub in action.choices.items()})
json.dump(out, sys.stdout)
"""


class CLIHelp(SphinxDirective):
    """``--help`` of ``arm-sqp`` and of each command, as literal blocks in sections."""

    has_content = False
    option_spec = {"width": directives.positive_int}

    def run(self) -> list[nodes.Node]:
        import json
        import subprocess
        import sys

        env = {**os.environ, "COLUMNS": str(self.options.get("width", 92))}
        proc = subprocess.run(
            [sys.executable, "-c", _HELP_SCRIPT], capture_output=True, text=True, env=env
        )
        if proc.returncode:
            raise self.error(f"arm-sqp's parser failed:\n{proc.stderr}")
        helps = json.loads(proc.stdout)
        out: list[nodes.Node] = [self._block(helps.pop(""))]
        for name, text in helps.items():
            section = nodes.section(ids=[nodes.make_id(f"arm-sqp-{name}")], names=[])
            section += nodes.title(text=f"arm-sqp {name}")
            section += self._block(text)
            out.append(section)
        return out

    @staticmethod
    def _block(text: str) -> nodes.literal_block:
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return block


# -- docstrings of re-exported constants ------------------------------------------------------
def _fill_data_docstring(app, what, name, obj, options, lines) -> None:
    if what != "data" or not name.startswith(ROOT + "."):
        return
    modname, _, attr = name.rpartition(".")
    doc = _attribute_doc(modname, attr)
    if doc:
        lines[:] = doc


# -- dataclass signatures ----------------------------------------------------------------------
def _factory_defaults(app, what, name, obj, options, signature, return_annotation):
    """A dataclass field with ``default_factory`` shows in ``inspect.signature`` as
    ``<factory>``, which is not Python (Sphinx then splits the signature at every comma):
    show the factory's value when it is short, else ``...``."""
    if what not in ("class", "exception") or not signature or "<factory>" not in signature:
        return None
    import dataclasses

    values = []
    for field in dataclasses.fields(obj) if dataclasses.is_dataclass(obj) else ():
        if field.init and field.default_factory is not dataclasses.MISSING:
            try:
                text = " ".join(repr(field.default_factory()).split())
                ast.parse(text, mode="eval")
            except Exception:  # noqa: BLE001 - no value to show
                text = "..."
            values.append(text if len(text) <= 48 else "...")
    for text in values:
        signature = signature.replace("<factory>", text, 1)
    return signature.replace("<factory>", "..."), return_annotation


# -- references by any import path ------------------------------------------------------------
_MISSING = object()


def _owned(obj: object, name: str) -> bool:
    """Whether ``obj`` (reached as attribute ``name``) belongs to arm_sqp, so that a reference
    to it may resolve here (a module's ``np`` or ``Path`` must not)."""
    if obj is _MISSING:
        return True
    if inspect.ismodule(obj):
        return obj.__name__.split(".")[0] == ROOT
    if getattr(typing, name, _MISSING) is obj or getattr(builtins, name, _MISSING) is obj:
        return False
    target = obj
    if isinstance(obj, property):
        target = obj.fget
    elif isinstance(obj, classmethod | staticmethod):
        target = obj.__func__
    if inspect.isclass(target) or inspect.isroutine(target):
        return (getattr(target, "__module__", None) or "").split(".")[0] == ROOT
    return True  # data: a constant, a dataclass default, a type alias


def _instance_attribute(cls: type, name: str) -> bool:
    """Whether instances of ``cls`` get attribute ``name`` (annotations, dataclass fields,
    ``__slots__`` or an assignment ``self.name = ...`` in a method)."""
    return any(name in _self_attributes(klass) for klass in cls.__mro__ if klass is not object)


@functools.cache
def _self_attributes(klass: type) -> frozenset[str]:
    names = set(getattr(klass, "__annotations__", {})) | set(getattr(klass, "__slots__", ()))
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
    except (OSError, TypeError, SyntaxError):
        return frozenset(names)
    for node in ast.walk(tree):
        if (
            isinstance(node, ast.Attribute)
            and isinstance(node.ctx, ast.Store)
            and isinstance(node.value, ast.Name)
            and node.value.id == "self"
        ):
            names.add(node.attr)
    return frozenset(names)


@functools.cache
def _locate(path: str) -> tuple[tuple[str, object], ...] | None:
    """The objects along ``path`` (longest importable module first, then attributes), or
    None if ``path`` names nothing of arm_sqp."""
    parts = path.split(".")
    if parts[0] != ROOT:
        return None
    for i in range(len(parts), 0, -1):
        try:
            obj: object = _import(".".join(parts[:i]))
            break
        except ImportError:
            continue
    else:
        return None
    chain = [(".".join(parts[:i]), obj)]
    for j in range(i, len(parts)):
        name = parts[j]
        parent = obj
        try:
            obj = inspect.getattr_static(parent, name)
        except AttributeError:
            if inspect.ismodule(parent):
                try:
                    obj = getattr(parent, name)  # lazy attributes (arm_sqp.viz)
                except AttributeError:
                    return None
            elif (
                j == len(parts) - 1
                and inspect.isclass(parent)
                and _instance_attribute(parent, name)
            ):
                obj = _MISSING
            else:
                return None
        if not _owned(obj, name):
            return None
        chain.append((".".join(parts[: j + 1]), obj))
    return tuple(chain)


class _Documented:
    """The names documented in the Python domain, and id(object) -> documented name."""

    def __init__(self, env) -> None:
        domain = env.get_domain("py")
        self.objects = domain.objects
        self.modules = domain.modules
        self.by_id: dict[int, str] = {}
        for name, _ in sorted(
            self.objects.items(), key=lambda kv: kv[1].aliased
        ):  # canonical first
            chain = _locate(name)
            if chain and chain[-1][1] is not _MISSING:
                obj = chain[-1][1]
                if not isinstance(obj, int | float | str | bool | type(None)):
                    self.by_id.setdefault(id(obj), name)
        for name in self.modules:
            module = _import(name)
            self.by_id.setdefault(id(module), name)

    def has(self, name: str) -> bool:
        return name in self.objects or name in self.modules

    def resolve(self, path: str) -> str | None:
        chain = _locate(path)
        if chain is None:
            return None
        parts = path.split(".")
        fallback = None
        for prefix, obj in reversed(chain):
            rest = parts[len(prefix.split(".")) :]
            bases = [prefix] if self.has(prefix) else []
            if obj is not _MISSING and id(obj) in self.by_id:
                bases.append(self.by_id[id(obj)])
            for base in bases:
                candidate = ".".join([base, *rest])
                if self.has(candidate):
                    return candidate
                fallback = fallback or base
        return fallback


def _context_modules(node) -> list[str]:
    """Where a relative name in a reference is looked up: the documented module and, for a
    reference inside an object's description, the module that defines that object."""
    modname = node.get("py:module")
    classname = node.get("py:class")
    out = []
    parent = node.parent
    while parent is not None and not isinstance(parent, addnodes.desc):
        parent = parent.parent
    fullnames = []
    if parent is not None:
        for sig in parent.findall(addnodes.desc_signature):
            if sig.get("module") and sig.get("fullname"):
                fullnames.append((sig["module"], sig["fullname"]))
            break
    elif modname and classname:
        fullnames.append((modname, classname))
    for module, fullname in fullnames:
        chain = _locate(f"{module}.{fullname}")
        if not chain:
            continue
        for _, obj in chain[1:]:
            defining = getattr(obj, "__module__", None)
            if isinstance(defining, str) and defining.startswith(ROOT):
                out.append(defining)
        out.append(_defining_module(module, fullname.split(".")[0]))
    if modname:
        out.append(modname)
    return list(dict.fromkeys(out))


def _candidates(node) -> list[str]:
    target = node["reftarget"].lstrip(".~")
    if target.startswith(ROOT + ".") or target == ROOT:
        return [target]
    classname = node.get("py:class")
    first, _, rest = target.partition(".")
    out = []
    for module in _context_modules(node):
        if classname:
            out.append(f"{module}.{classname}.{target}")
        out.append(f"{module}.{target}")
        bound = _bound_by_import(module, first)
        if bound:
            out.append(f"{bound}.{rest}" if rest else bound)
    return out


def _missing_reference(app, env, node, contnode):
    if node.get("refdomain") != "py":
        return None
    documented = _DOCUMENTED.get(id(env))
    if documented is None:
        documented = _DOCUMENTED[id(env)] = _Documented(env)
    for path in _candidates(node):
        name = documented.resolve(path)
        if name is None:
            continue
        if name in documented.objects:
            entry = documented.objects[name]
            docname, anchor = entry.docname, entry.node_id
        else:
            entry = documented.modules[name]
            docname, anchor = entry.docname, entry.node_id
        return make_refnode(app.builder, node["refdoc"], docname, anchor, contnode, name)
    return None


_DOCUMENTED: dict[int, _Documented] = {}  # built once the domain holds every object


def _forget(app, env, *args) -> None:
    _DOCUMENTED.clear()


def _check_pages(app) -> None:
    """Every subpackage of arm_sqp has a page: one without would be left out silently."""
    root = _import(ROOT)
    pages = set(app.config.arm_sqp_api_pages)
    for info in pkgutil.iter_modules(root.__path__, ROOT + "."):
        if info.ispkg and info.name not in pages:
            logger.warning(
                "package %s has no API page: add it to arm_sqp_api_pages in docs/conf.py "
                "and a page with '.. api-package:: %s' to docs/api/",
                info.name,
                info.name,
            )


def setup(app):
    app.add_config_value("arm_sqp_api_pages", [], "env")
    app.add_directive("api-package", APIPackage)
    app.add_directive("cli-help", CLIHelp)
    app.connect("autodoc-process-docstring", _fill_data_docstring)
    app.connect("autodoc-process-signature", _factory_defaults)
    app.connect("missing-reference", _missing_reference)
    app.connect("env-updated", _forget)
    app.connect("builder-inited", _check_pages)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
