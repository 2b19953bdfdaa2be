"""The docs' generated parts, as Sphinx directives: the config reference (:mod:`configref`), the exit codes
(:mod:`flexrt.errors`), the record fields of a run folder (:mod:`flexrt.master.records`), and the API pages, one per
module of ``flexrt`` and ``emulator``, written into ``docs/api/`` before the sources are read."""

from __future__ import annotations

import argparse
import importlib
import inspect
import pkgutil
import re
from pathlib import Path

import configref
from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import nested_parse_with_titles

PACKAGES = ("flexrt", "emulator")
logger = logging.getLogger(__name__)


def _cell(text: str) -> str:
    """Text as one reST table cell: its ``literals`` kept as literals, every other markup character escaped (a word
    ending in ``_`` is no reference)."""
    parts = re.split(r"(``[^`]+``)", text)
    return "".join(part if part.startswith("``") and part.endswith("``") and len(part) > 4 else _escaped(part)
                   for part in parts) or " "


def _escaped(text: str) -> str:
    text = text.replace("\\", "\\\\").replace("|", "\\|").replace("*", "\\*").replace("`", "\\`")
    return re.sub(r"_(?=\W|$)", r"\\_", text)


def _list_table(header: list[str], rows: list[list[str]], widths: str) -> list[str]:
    out = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths}", ""]
    for row in [header, *rows]:
        out.append(f"   * - {row[0]}")
        out += [f"     - {c}" for c in row[1:]]
    return out


class _Generated(SphinxDirective):
    """A directive whose output is reST it generates (titles allowed): used from a page as ``{eval-rst}``, so that
    the generated text is parsed as reST, not as the page's Markdown."""

    def lines(self) -> list[str]:
        raise NotImplementedError

    def run(self) -> list[nodes.Node]:
        container = nodes.section()
        container.document = self.state.document
        nested_parse_with_titles(self.state, StringList(self.lines(), source="(generated)"), container,
                                 self.content_offset)
        return container.children


class ConfigReference(_Generated):
    """Every key of the run configuration, one table per section (the top-level keys first)."""

    def lines(self) -> list[str]:
        keys = configref.config_keys()
        for k in keys:
            if not k.description:  # a warning, so an error under -W: every key is described
                logger.warning("config key %s has no description (a #: comment above %s.%s)",
                               k.path, k.owner.__qualname__, k.field, location=self.get_location())
        sections: dict[str, list[configref.Key]] = {}
        for k in keys:
            sections.setdefault(k.section, []).append(k)
        out: list[str] = []
        for name, ks in sections.items():
            title = "Top-level keys" if name == "(top level)" else f"``{name}:``"
            out += [title, "~" * len(title), ""]
            rows = [[f"``{k.path}``", _cell(k.type), f"``{k.default}``" if k.default else " ", _cell(k.unit),
                     _cell(k.bound.split(" ", 2)[0] + " " + k.bound.split(" ", 2)[1] if k.bound else ""),
                     _cell(configref._UNIT.sub("", k.description))] for k in ks]
            out += _list_table(["key", "type", "default", "unit", "range", "meaning"], rows, "22 12 12 8 12 34")
            out.append("")
        return out


class ExitCodes(_Generated):
    """The exit code of every error class of :mod:`flexrt.errors`."""

    def lines(self) -> list[str]:
        errors = importlib.import_module("flexrt.errors")
        classes = [c for _, c in inspect.getmembers(errors, inspect.isclass)
                   if issubclass(c, errors.FlexrtError) and c.__module__ == errors.__name__]
        classes.sort(key=lambda c: (c.exit_code, c.__name__))
        rows = [["0", "(none)", "the command did what it was asked"]]
        rows += [[str(c.exit_code), f":class:`~flexrt.errors.{c.__name__}`", _cell(inspect.getdoc(c) or "")]
                 for c in classes]
        rows += [["130", "(Ctrl-C)", "interrupted outside a run's own stop sequence"]]
        return _list_table(["exit", "error", "meaning"], rows, "8 22 70")


class RecordFields(_Generated):
    """The fields of ``records.npz``: the dtype the loop records (:data:`flexrt.master.records.ROW`), each with its
    unit and meaning from the module's field table; a field without its line there is a build error."""

    def lines(self) -> list[str]:
        records = importlib.import_module("flexrt.master.records")
        table = _field_table(records.__doc__ or "")
        rows = []
        for name in records.ROW.names:
            if name not in table:
                raise self.error(f"records field {name!r} has no line in flexrt.master.records' field table")
            unit, meaning = table[name]
            rows.append([f"``{name}``", _cell(unit), _cell(meaning)])
        return _list_table(["field", "unit", "meaning"], rows, "20 10 70")


def _help_text(action: argparse.Action) -> str:
    text = action.help or ""
    if "%(" in text:
        text = text % {**vars(action), "prog": ""}
    return text


def option_rows(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """(option, help) for every argument of ``parser``, its subcommands aside; an argument without help is a
    warning, so an error of the build."""
    rows = []
    for a in parser._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = ", ".join(a.option_strings) or a.metavar or a.dest
        if a.option_strings and a.nargs != 0:
            name += f" {a.metavar or (('{' + ','.join(map(str, a.choices)) + '}') if a.choices else a.dest.upper())}"
        elif not a.option_strings and a.choices:
            name = "{" + ",".join(map(str, a.choices)) + "}"
        help_text = _help_text(a)
        if not help_text or help_text == argparse.SUPPRESS:
            logger.warning("%s: the argument %s has no help", parser.prog, name)
        if help_text and a.default not in (None, False, argparse.SUPPRESS) and a.option_strings \
                and "default" not in help_text:
            help_text += f" (default: {a.default})"
        rows.append((name, help_text))
    return rows


class CommandReference(_Generated):
    """Every command and option of a parser (``module:function`` returning it): its usage, description and one
    table of options per subcommand."""

    required_arguments = 1

    def lines(self) -> list[str]:
        module, _, func = self.arguments[0].partition(":")
        parser = getattr(importlib.import_module(module), func)()
        out: list[str] = []
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        parsers = [(parser.prog, parser)] if not subs else []
        for sub in subs:
            helps = {c.dest: c.help for c in sub._choices_actions}
            parsers += [(p.prog, p) for name, p in sub.choices.items() if helps.get(name) != argparse.SUPPRESS]
        for prog, p in parsers:
            out += [f"``{prog}``", "~" * (len(prog) + 4), ""]
            desc = p.description or next((c.help for s in subs for c in s._choices_actions
                                          if f"{parser.prog} {c.dest}" == prog), "")
            if desc:
                out += [_cell(desc), ""]
            out += [".. code-block:: text", "", *("   " + line for line in p.format_usage().strip().splitlines()), ""]
            rows = [[f"``{n}``", _cell(h)] for n, h in option_rows(p)]
            if rows:
                out += _list_table(["argument", "meaning"], rows, "30 70")
            out.append("")
        return out


def _field_table(doc: str) -> dict[str, tuple[str, str]]:
    """A docstring's reST simple table of ``field unit meaning`` (columns by its ``===`` rulers): field -> (unit,
    meaning), a meaning's continuation lines joined."""
    lines = doc.splitlines()
    rulers = [i for i, line in enumerate(lines) if re.match(r"^=+( +=+)+\s*$", line)]
    if len(rulers) < 3:
        return {}
    starts = [m.start() for m in re.finditer(r"=+", lines[rulers[0]])]
    table: dict[str, tuple[str, str]] = {}
    last = ""
    for line in lines[rulers[1] + 1:rulers[2]]:
        cells = [line[a:b].strip() for a, b in zip(starts, [*starts[1:], None], strict=True)]
        if cells[0]:
            last = cells[0]
            table[last] = (cells[1], cells[2])
        elif last:
            unit, meaning = table[last]
            table[last] = (unit, f"{meaning} {cells[2]}")
    return table


def modules() -> list[str]:
    names: list[str] = []
    for pkg in PACKAGES:
        mod = importlib.import_module(pkg)
        names.append(pkg)
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, f"{pkg}.") if not m.name.endswith("__main__")]
    return sorted(names)


def write_api_pages(app: Sphinx) -> None:
    """``docs/api/``: an index and one autodoc page per module (rewritten only when changed, so that an
    incremental build stays incremental)."""
    out = Path(app.srcdir) / "api"
    out.mkdir(exist_ok=True)
    names = modules()
    pages = {"index.rst": "\n".join(["API", "===", "", "One page per module, from its docstrings.", "",
                                     ".. toctree::", "   :maxdepth: 1", "", *(f"   {n}" for n in names), ""])}
    for n in names:
        pages[f"{n}.rst"] = "\n".join([f"``{n}``", "=" * (len(n) + 4), "", f".. automodule:: {n}",
                                       "   :members:", "   :undoc-members:", "   :ignore-module-all:", ""])
    for old in out.glob("*.rst"):
        if old.name not in pages:
            old.unlink()
    for name, text in pages.items():
        path = out / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def setup(app: Sphinx) -> dict[str, object]:
    app.add_directive("flexrt-config-reference", ConfigReference)
    app.add_directive("flexrt-exit-codes", ExitCodes)
    app.add_directive("flexrt-commands", CommandReference)
    app.add_directive("flexrt-record-fields", RecordFields)
    app.connect("builder-inited", write_api_pages)
    app.connect("missing-reference", resolve_owner)
    app.connect("autodoc-process-docstring", escape_bars)
    app.connect("autodoc-skip-member", skip_foreign)
    app.connect("autodoc-process-signature", plain_signature)
    return {"parallel_read_safe": True, "parallel_write_safe": True}


# --- references the API pages do not list (a private helper, an instance attribute): checked, then linked to the
# page of their owner. A name that exists nowhere stays a warning, so an error of the build.

def _candidates(target: str, module: str | None, klass: str | None) -> list[tuple[object, list[str]]]:
    """Each reading of ``target`` (in its class, in its module, as written): the deepest importable module and the
    names after it."""
    target = target.lstrip("~.")
    fulls = [f"{module}.{klass}.{target}"] if module and klass else []
    fulls += [f"{module}.{target}"] if module else []
    fulls.append(target)
    out = []
    for full in fulls:
        parts = full.split(".")
        for i in range(len(parts), 0, -1):
            try:
                out.append((importlib.import_module(".".join(parts[:i])), parts[i:]))
                break
            except ImportError:
                continue
    return out


def _exists(obj: object, rest: list[str]) -> str | None:
    """The documented owner (a module, class or function, by its full name) of the attribute ``rest`` names in
    ``obj``, or None when there is no such attribute (one set as ``self.name`` in a class's source counts)."""
    owner = obj
    for i, name in enumerate(rest):
        last = i == len(rest) - 1
        if hasattr(owner, name):
            value = getattr(owner, name)
            if name.startswith("_") or last or not (inspect.isclass(value) or inspect.ismodule(value)):
                if last and not name.startswith("_") and (inspect.isclass(value) or inspect.isroutine(value)):
                    owner = value  # a documented class or function of its own module
                return _full_name(owner)
            owner = value
            continue
        if inspect.isclass(owner) and last:
            try:
                src = inspect.getsource(owner)
            except (OSError, TypeError):
                return None
            if re.search(rf"\bself\.{re.escape(name)}\s*(:|=[^=])", src):
                return _full_name(owner)
        return None
    return _full_name(owner)


def _full_name(obj: object) -> str:
    if inspect.ismodule(obj):
        return obj.__name__
    return f"{obj.__module__}.{obj.__qualname__}"


def resolve_owner(app: Sphinx, env, node, contnode):  # noqa: ANN001, ANN201 (Sphinx's missing-reference event)
    if node.get("refdomain") != "py":
        return None
    for obj, rest in _candidates(node["reftarget"], node.get("py:module"), node.get("py:class")):
        if obj.__name__.split(".")[0] in PACKAGES and (target := _exists(obj, rest)) is not None:
            break
    else:
        return None
    if target.split(".")[0] not in PACKAGES:
        return None
    domain = env.get_domain("py")
    for role in ("class", "func", "mod", "obj"):
        ref = domain.resolve_xref(env, node["refdoc"], app.builder, role, target, node, contnode)
        if ref is not None:
            return ref
    return None


_ABS = re.compile(r"(?<![\\`|])\|([^|`\n]{1,40})\|(?![_|`])")


def escape_bars(app, what, name, obj, options, lines):  # noqa: ANN001, ANN201 (autodoc-process-docstring)
    """The docstrings write an absolute value as ``|x|``: plain text, not a reST substitution."""
    in_table = False
    for i, line in enumerate(lines):
        if re.match(r"^\s*[=+-]{3,}", line):
            in_table = not in_table if line.strip().startswith("=") else in_table
        lines[i] = _ABS.sub(r"\\|\1\\|", line)


def plain_signature(app, what, name, obj, options, signature, return_annotation):  # noqa: ANN001, ANN201
    """A class's signature without its annotations (a dataclass's are strings Sphinx cannot parse; the types are
    in the code and in the config reference)."""
    if what != "class" or not signature:
        return None
    try:
        sig = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    params = [p.replace(annotation=inspect.Parameter.empty) for p in sig.parameters.values()]
    return str(sig.replace(parameters=params, return_annotation=inspect.Signature.empty)), None


def skip_foreign(app, what, name, obj, skip, options):  # noqa: ANN001, ANN201 (autodoc-skip-member)
    """A name a module imports from a library (``clip = np.clip``) is not documented as the module's."""
    mod = getattr(obj, "__module__", None)
    if (inspect.isroutine(obj) or inspect.isclass(obj)) and mod and mod.split(".")[0] not in PACKAGES:
        return True
    return None
