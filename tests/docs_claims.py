"""What the docs claim about the code, checked against the code itself (`tests/test_docs_claims.py`).

Why a checker of its own: a reading of 30 claims in README.md and docs/ found a third of them false
or stale (issue #33) — flags that no parser had, a checkpoint path the code never wrote, a storage
tree from before `runs/<profile>/dataset/`. Nothing here is a list of what the docs should say: the
commands come from the argparse parsers (found by running each module's ``__main__`` path with
``parse_args`` intercepted, so nothing is executed past argument parsing and no subprocess is
started), the repository paths from the tree, and the generated paths under ``storage/`` from a
listing of what the tiny run writes (`tests/fixtures/tiny_storage.txt`, itself compared with the
real tiny run whenever one is present, as on CI). So a command, flag or path added by anyone is
covered the moment a doc names it, and one renamed or removed fails the doc that still names it.

Scanned: code spans and fenced code blocks of README.md, docs/*.md and storage/README.md (prose is
not a claim about a name; rendered report pages under docs/results/ are generated, not written).

    python -m tests.docs_claims --write-listing   # after a real tiny run: refresh the storage listing
"""

from __future__ import annotations

import argparse
import fnmatch
import importlib.util
import re
import runpy
import sys
import warnings
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LISTING = Path("tests/fixtures/tiny_storage.txt")
#: The packages of this repository: ``python -m`` of anything else (dask, pytest) is not ours to check.
OUR_PACKAGES = ("ragrasp", "flows", "tasks", "tests")
#: Top-level names a repository path can start with (anything else in a code span is not a path here).
TOP_LEVEL = ("ragrasp", "tasks", "flows", "docs", "scripts", "tests", "storage", ".ci")
TOP_FILES = ("prefect.yaml", "pyproject.toml", "README.md")
#: Generated paths under storage/ that the tiny run does not write, and what does.
OTHER_WRITERS = {
    "storage/runs/*/test": "python -m ragrasp.testset.read (a test-set read of the run)",
    "storage/profiles": "python -m ragrasp.studies.gai_validation_run (a validation run's profile)",
    "storage/fixtures": "the tiny_import fixture maker that .ci/run calls before the tiny_import run",
    "storage/ci": ".ci/run's smoke reads of the tiny test sets",
    "storage/imports": "an example --root of `ragrasp import` (any folder is a dataset root)",
    "storage/cache": "runs of mesh objects (the CoACD decomposition cache; the tiny run's shapes are analytic)",
}
#: Folders of the tiny run listed without their contents (result records, Zarr internals).
OPAQUE = ("prefect-results", "prefect-locks")


def doc_files(root: Path = ROOT) -> list[Path]:
    """README.md, docs/*.md (not the generated docs/results/ pages) and storage/README.md."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md")), root / "storage" / "README.md"]


@dataclass(frozen=True)
class Snippet:
    """One code span or one line of a fenced block, with where it was found."""

    doc: str
    section: str
    text: str
    block: bool


def snippets(path: Path, root: Path = ROOT) -> list[Snippet]:
    """Every inline code span and every line of every fenced block, tagged with its ``#`` heading; the
    blocks `ragrasp.docs_render.sync` renders are left out."""
    doc, section, out, fence, rendered = str(path.relative_to(root)), "", [], None, False
    for line in path.read_text().splitlines():
        if re.match(r"<!-- /?docs_sync:\w+ -->", line.strip()):
            rendered = not line.strip().startswith("<!-- /")
            continue
        if rendered:  # a rendered record names the command as it was run at its commit: history, not a claim
            continue
        if fence is not None:
            if line.strip().startswith("```"):
                fence = None
            elif fence in ("", "bash", "sh", "console", "text"):
                out.append(Snippet(doc, section, line.strip(), True))
            continue
        if line.strip().startswith("```"):
            fence = line.strip()[3:].strip()
            continue
        if line.startswith("#"):
            section = line.lstrip("#").strip()
        out += [Snippet(doc, section, s, False) for s in re.findall(r"`([^`\n]+)`", line)]
    return out


_TREE = re.compile(r"^(?P<indent>(?:│   |    )*)[├└]── (?P<name>\S+)")


def tree_paths(path: Path) -> list[str]:
    """The paths a layout tree in a fenced block names (``storage/`` then ``├── runs/<profile>/`` lines,
    one level per 4 characters of indent): each entry joined to its parents."""
    out: list[str] = []
    stack: list[str] = []
    for line in path.read_text().splitlines():
        if re.fullmatch(r"(storage|ragrasp)/", line.strip()):
            stack = [line.strip().rstrip("/")]
        elif stack and (m := _TREE.match(line)):
            depth = len(m.group("indent")) // 4 + 1
            stack = stack[:depth] + [m.group("name").rstrip("/")]
            out.append("/".join(stack) + ("/" if m.group("name").endswith("/") else ""))
        elif line.startswith("```"):
            stack = []
    return out


# --- commands ---------------------------------------------------------------------------------------


class _Captured(BaseException):  # BaseException: a module's `except Exception` must not swallow it
    def __init__(self, parser: argparse.ArgumentParser):
        self.parser = parser


@cache
def module_parser(module: str) -> argparse.ArgumentParser | None:
    """The argparse parser ``python -m MODULE`` builds, taken at its first ``parse_args`` call (nothing
    past argument parsing runs); None when the module parses no arguments with argparse (a module whose
    source names neither argparse nor a ``main(argv)`` is not run at all)."""
    spec = importlib.util.find_spec(module)
    origin = Path(spec.origin) if spec and spec.origin else None
    if origin is not None and origin.name == "__init__.py":  # `python -m PACKAGE` runs its __main__.py
        origin = origin.with_name("__main__.py")
    source = origin.read_text() if origin is not None and origin.is_file() else ""
    if not re.search(r"argparse|parse_args|def main\(argv|run_cli\(", source):  # run_cli: flows/entry.py
        return None  # a __main__ that reads sys.argv itself would do its work: never run it

    def capture(self, *a, **k):
        raise _Captured(self)

    saved = argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args, sys.argv
    argparse.ArgumentParser.parse_args = argparse.ArgumentParser.parse_known_args = capture  # type: ignore[method-assign]
    sys.argv = [module, "--help"]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # "found in sys.modules": re-running is the point
            runpy.run_module(module, run_name="__main__", alter_sys=False)
    except _Captured as got:
        return got.parser
    except SystemExit:
        return None
    finally:
        argparse.ArgumentParser.parse_args, argparse.ArgumentParser.parse_known_args, sys.argv = saved
    return None


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    return {k: v for a in parser._actions if isinstance(a, argparse._SubParsersAction) for k, v in a.choices.items()}


def _options(parser: argparse.ArgumentParser) -> set[str]:
    return {s for a in parser._actions for s in a.option_strings}


def all_options(parser: argparse.ArgumentParser) -> set[str]:
    """Every flag of a parser and of all its sub-parsers."""
    return _options(parser).union(*(all_options(p) for p in _subparsers(parser).values()))


@dataclass(frozen=True)
class Command:
    """A command a doc names: ``ragrasp SUB …`` (module ragrasp.cli) or ``python -m MODULE …``."""

    module: str
    words: tuple[str, ...]  # what follows the module, up to a comment or shell operator

    @property
    def shown(self) -> str:
        return ("ragrasp " if self.module == "ragrasp.cli" else f"python -m {self.module} ") + " ".join(self.words)


_STOP = {"#", "|", "||", ";", "&&", "<", ">", "2>", ">>", "=", "→", "->", "/"}
_FLAG = re.compile(r"^(--?[A-Za-z][\w-]*)")


def _words(tail: str) -> tuple[str, ...]:
    out = []
    for w in tail.split():
        if w in _STOP or w.startswith("#") or w.startswith("`"):
            break
        w = w.strip("[](),;:")
        if w:
            out.append(w)
    return tuple(out)


def commands(text: str) -> list[Command]:
    """The ``ragrasp SUB`` and ``python -m MODULE`` commands in one snippet (several may share a line)."""
    out = []
    for m in re.finditer(r"(?:^|[\s(=/])(?:ragrasp\s+(?=[a-z])|python3?\s+-m\s+(?P<mod>[\w.<>*]+))(?P<tail>.*)", text):
        mod, tail = m.group("mod"), m.group("tail")
        if text[: m.start()].count('"') % 2:  # a command quoted as another's argument ends at its quote
            tail = tail.split('"')[0]
        tail = re.sub(r'"[^"]*"', "STRING", tail)
        # a later command on the same line ends this one
        tail = re.split(r"\s(?:python3?\s+-m|\.venv/bin/ragrasp|ragrasp)\s", " " + tail)[0]
        out.append(Command(mod or "ragrasp.cli", _words(tail)))
    return out


def _placeholder(word: str) -> bool:
    return bool(re.search(r"[<>*…]|\.\.\.|\|", word)) or word.endswith(".")


def check_command(cmd: Command) -> list[str]:
    """What is wrong with one named command: its module, its sub-commands and positional choices, its
    flags, its ``--profile`` value. Words are read as argparse would: a flag that takes a value takes the
    next word, positionals are taken in order, a sub-parser's words continue in the sub-parser."""
    if cmd.module.split(".")[0] not in OUR_PACKAGES or _placeholder(cmd.module):
        return []
    try:
        spec = importlib.util.find_spec(cmd.module)
    except ModuleNotFoundError:
        spec = None
    if spec is None:
        return [f"`{cmd.shown}`: no module {cmd.module}"]
    parser = module_parser(cmd.module)
    if parser is None:
        return [f"`{cmd.shown}`: {cmd.module} builds no argparse parser"] if any(_FLAG.match(w) for w in cmd.words) else []
    errors, name = [], "ragrasp" if cmd.module == "ragrasp.cli" else cmd.module
    actions = {s: a for a in parser._actions for s in a.option_strings}
    positionals = [a for a in parser._actions if not a.option_strings]
    words, i = list(cmd.words), 0
    while i < len(words):
        w = words[i]
        i += 1
        if w.startswith("-") and not re.fullmatch(r"-[\d.]+", w):
            m = _FLAG.match(w)
            action = actions.get(m.group(1)) if m else None
            if m and action is None:
                errors.append(f"`{cmd.shown}`: {name} has no flag {m.group(1)}")
            if action is not None and action.nargs != 0 and "=" not in w:
                n = {None: 1, "?": 1}.get(action.nargs, action.nargs)
                values = []
                while i < len(words) and (len(values) < n if isinstance(n, int) else not words[i].startswith("-")):
                    values.append(words[i])
                    i += 1
                if action.dest == "profile" and values:
                    errors += check_profile_value(cmd, values[0])
            continue
        if not positionals:
            continue
        pos = positionals[0] if positionals[0].nargs in ("*", "+", argparse.REMAINDER) else positionals.pop(0)
        if pos.nargs == argparse.REMAINDER:
            break  # the rest is handed on (`ragrasp bench evaluator …`)
        if pos.choices is not None and not _placeholder(w) and w not in pos.choices:
            what = "sub-command" if isinstance(pos, argparse._SubParsersAction) else f"{pos.dest!r} value"
            errors.append(f"`{cmd.shown}`: {name} has no {what} {w!r} (it has {', '.join(sorted(pos.choices))})")
            break
        if isinstance(pos, argparse._SubParsersAction):
            if _placeholder(w):  # `flows.gai stage1|stage3`: any of them
                for sub in pos.choices.values():
                    actions.update({s: a for a in sub._actions for s in a.option_strings})
                positionals = []
                continue
            parser = pos.choices[w]
            name = f"{name} {w}"
            actions.update({s: a for a in parser._actions for s in a.option_strings})
            positionals = [a for a in parser._actions if not a.option_strings]
    return errors


def check_profile_value(cmd: Command, value: str) -> list[str]:
    """`--profile X`: a built-in name, a placeholder (P, P.yaml), or a ``.yaml`` path that exists or that a
    doc tells the reader to write (a ``# name.yaml`` block) or a command writes under storage/."""
    from ragrasp.profiles import builtin_profiles

    if value in builtin_profiles() or _placeholder(value) or re.fullmatch(r"[A-Z]+(\.ya?ml)?", value) or value.startswith("$"):
        return []
    if value.endswith((".yaml", ".yml")):
        if "/" in value or value in _yaml_written_by_docs():
            return []
        return [f"`{cmd.shown}`: --profile {value} is no built-in profile and no file a doc writes "
                f"(a bare name is looked up in ragrasp/profiles/, a path must exist)"]  # fmt: skip
    return [f"`{cmd.shown}`: --profile {value} is no built-in profile ({', '.join(builtin_profiles())})"]


@cache
def _yaml_written_by_docs() -> frozenset[str]:
    names = set()
    for doc in doc_files():
        names |= set(re.findall(r"^#\s*([\w.-]+\.ya?ml)\s*$", doc.read_text(), re.M))
    return frozenset(names)


# --- bare flags ---------------------------------------------------------------------------------------


def bare_flags(snips: list[Snippet]) -> list[tuple[Snippet, str]]:
    """Flags in a span that starts with one (``--units m|cm|mm``): the span names no command of its own."""
    out = []
    for s in snips:
        if not s.block and s.text.startswith("-") and not commands(s.text):
            out += [(s, m.group(1)) for w in s.text.split() if (m := _FLAG.match(w))]
    return out


def check_bare_flags(snips: list[Snippet]) -> list[str]:
    """A bare flag must be a flag of a command its section names (or, in a section naming none, of any
    command the docs name), so a flag left behind by a rename fails where it is written."""
    cmds_by_section: dict[tuple[str, str], set[Command]] = {}
    for s in snips:
        cmds_by_section.setdefault((s.doc, s.section), set()).update(commands(s.text))
    everything = set().union(*cmds_by_section.values())
    errors = []
    for s, flag in bare_flags(snips):
        named = cmds_by_section.get((s.doc, s.section)) or everything
        if not any(flag in _flags_of(c) for c in named):
            where = ", ".join(sorted({c.shown.split()[0] if c.module == "ragrasp.cli" else c.module for c in named}))
            errors.append(f"{s.doc} § {s.section}: `{s.text}`: {flag} is no flag of the commands this section names ({where})")
    return errors


def _flags_of(cmd: Command) -> set[str]:
    """The flags a command accepts; ``python -m flows.*`` stands for every module of that package."""
    if cmd.module.split(".")[0] not in OUR_PACKAGES:
        return set()
    if cmd.module.endswith(".*"):
        pkg = cmd.module[:-2]
        mods = [f"{pkg}.{p.stem}" for p in sorted((ROOT / pkg.replace(".", "/")).glob("*.py")) if p.stem != "__init__"]
        return set().union(*(_flags_of(Command(m, ())) for m in mods))
    if _placeholder(cmd.module):
        return set()
    try:
        parser = module_parser(cmd.module) if importlib.util.find_spec(cmd.module) else None
    except ModuleNotFoundError:
        parser = None
    if parser is None:
        return set()
    subs = _subparsers(parser)
    if cmd.module == "ragrasp.cli":  # `ragrasp SUB`: that sub-command's flags only
        return _options(parser) | (all_options(subs[cmd.words[0]]) if cmd.words and cmd.words[0] in subs else set())
    return all_options(parser)


# --- paths ------------------------------------------------------------------------------------------


def named_paths(text: str) -> list[str]:
    """Repository paths in one snippet: words starting with a top-level folder or naming a top file."""
    out = []
    for w in re.split(r"[\s=]+", text):
        w = re.sub(r":\d+$", "", w.strip("`'\"()[],;:"))  # `ragrasp/das/train.py:146`: the file
        w = w.removeprefix("./").removeprefix("$PWD/")
        head = w.split("/")[0]
        if (head in TOP_LEVEL and "/" in w) or w in TOP_FILES:
            if "://" not in w and not w.startswith(("ragrasp.", "flows.")):
                out.append(w)
    return out


def _glob(path: str) -> str:
    """A doc path as a glob: ``<profile>``, ``…``, ``SSS``/``NNNNNN``/``XXX`` are placeholders."""
    g = re.sub(r"<[^>/]*>", "*", path)
    g = g.replace("…", "*").replace("...", "*")
    return re.sub(r"([A-Z])\1{2,}", "*", g)


def check_path(path: str, root: Path, listing: list[str]) -> str | None:
    """None when ``path`` exists in the tree, or (under storage/) in what the tiny run or a named
    command writes; else what is wrong."""
    test = None
    if "::" in path:  # tests/test_x.py::test_name
        path, test = path.split("::", 1)
    if path.startswith("storage/") and path.rstrip("/") != "storage" and path != "storage/README.md":
        return check_storage_path(path, listing)
    pattern = _glob(path).rstrip("/")
    if "*" in pattern:
        if next(iter(root.glob(pattern)), None) is not None:
            return None
    elif (root / pattern).exists():
        if test and not re.search(rf"^def {re.escape(test)}\(", (root / pattern).read_text(), re.M):
            return f"{path}::{test}: no such test in {path}"
        return None
    return f"{path}: no such file or folder in the repository"


def check_storage_path(path: str, listing: list[str]) -> str | None:
    parts = _glob(path).rstrip("/").split("/")
    for prefix in OTHER_WRITERS:
        pre = prefix.split("/")
        if len(parts) >= len(pre) and all(fnmatch.fnmatchcase(p, q) or p == "*" for p, q in zip(parts, pre)):
            return None
    from ragrasp.profiles import builtin_profiles

    # a run's or report's folder: any profile's has the tiny run's layout
    if len(parts) > 2 and parts[1] in ("runs", "reports") and (parts[2] in builtin_profiles() or parts[2] == "*"):
        parts[2] = "tiny"
    for entry in listing:
        segs = entry.rstrip("/").split("/")
        if len(segs) >= len(parts) and all(fnmatch.fnmatchcase(s, p) for s, p in zip(segs, parts)):
            return None
        if (segs[-1] in OPAQUE or segs[-1].endswith(".zarr")) and _opaque_prefix(segs, parts):
            return None
    return f"{path}: the tiny run writes no such path ({LISTING}) and no command in OTHER_WRITERS does"


def _opaque_prefix(segs: list[str], parts: list[str]) -> bool:
    """A path inside a folder the listing keeps closed (a Zarr group, Prefect's records)."""
    return len(parts) > len(segs) and all(fnmatch.fnmatchcase(s, p) for s, p in zip(segs, parts))


def read_listing(root: Path = ROOT) -> list[str]:
    return [ln for ln in (root / LISTING).read_text().splitlines() if ln and not ln.startswith("#")]


def storage_listing(storage: Path) -> list[str]:
    """Every path a run wrote under ``storage`` (``storage/…``, folders with a trailing ``/``): Zarr
    groups and Prefect's records closed, hex digests as ``<hash>`` so a code change keeps the list."""
    out: set[str] = set()

    def walk(d: Path, rel: str) -> None:
        for p in sorted(d.iterdir()):
            name = re.sub(r"[0-9a-f]{8,}", "<hash>", p.name)
            r = f"{rel}/{name}"
            if p.is_dir():
                out.add(r + "/")
                if not (p.name in OPAQUE or p.name.endswith(".zarr")):
                    walk(p, r)
            elif not p.name.startswith("."):
                out.add(r)

    walk(storage, "storage")
    return sorted(out)


# --- figures ----------------------------------------------------------------------------------------

#: A result figure as reports print them: a one-decimal percentage, a ratio, a signed points difference.
FIGURE = re.compile(r"(?<![\w.])\d+\.\d\s?%|(?<![\w.])\d+\.\d+\s?×|(?<![\w.])[+−]\d+\.\d\b")


def typed_figures(root: Path = ROOT) -> list[str]:
    """Result figures typed by hand: any outside a block `ragrasp.docs_render.sync` renders (the rendered
    ones are re-derived from the committed reports, so only they can be kept true)."""
    out = []
    for doc in doc_files(root):
        rendered = False
        for i, line in enumerate(doc.read_text().splitlines(), 1):
            if re.match(r"<!-- /?docs_sync:\w+ -->", line.strip()):
                rendered = not line.strip().startswith("<!-- /")
            elif not rendered and (found := FIGURE.findall(line)):
                out.append(f"{doc.relative_to(root)}:{i}: {', '.join(found)} typed by hand: {line.strip()[:100]}")
    return out


# --- the whole check ----------------------------------------------------------------------------------


def check_docs(root: Path = ROOT, tree: Path = ROOT) -> list[str]:
    """Every false claim the docs under ``root`` make about commands, flags and paths (checked against
    the code and the repository tree at ``tree``), one line each."""
    snips = [s for doc in doc_files(root) for s in snippets(doc, root)]
    listing = read_listing(tree)
    errors, seen = [], set()
    for s in snips:
        for cmd in commands(s.text):
            for e in check_command(cmd):
                errors.append(f"{s.doc} § {s.section}: {e}")
        for p in named_paths(s.text):
            if (p, s.doc) not in seen and (e := check_path(p, tree, listing)):
                seen.add((p, s.doc))
                errors.append(f"{s.doc} § {s.section}: `{s.text}`: {e}")
    for doc in doc_files(root):
        for p in tree_paths(doc):
            if e := check_path(p, tree, listing):
                errors.append(f"{doc.relative_to(root)}: layout tree: {e}")
    return list(dict.fromkeys(errors + check_bare_flags(snips)))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write-listing", action="store_true", help=f"rewrite {LISTING} from storage/ (a real tiny run)")
    args = ap.parse_args()
    if args.write_listing:
        from ragrasp.atomic import write_text

        listing = [e for e in storage_listing(ROOT / "storage")
                   if check_storage_path(e, []) is not None and e != "storage/README.md"]  # fmt: skip
        head = "# what the tiny run writes under storage/ (python -m tests.docs_claims --write-listing)\n"
        write_text(head + "".join(e + "\n" for e in listing), ROOT / LISTING)
    else:
        print("\n".join(check_docs()) or "docs claims: all true")
