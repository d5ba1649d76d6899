"""Convention checks over the whole public API (STYLE.md sections 2-7).

The public API is every name in ``jaxpbr.__all__`` and in the ``__all__`` of every
public module (a submodule of ``jaxpbr`` whose dotted path has no component starting
with ``_``). The checks find new modules and names by themselves; each one is also
run on a deliberately bad dummy (the ``test_checker_*`` tests) so that it cannot pass
vacuously.

For every public function:

- options (parameters with a default) are keyword-only, unless listed in
  ``POSITIONAL_OPTIONS_ALLOWED`` with a reason;
- a parameter named ``key`` (a PRNG key) is the first parameter;
- no parameter is called ``roughness`` (``perceptual_roughness`` or ``alpha``);
- every parameter and the return value are annotated, the annotations resolve at
  run time (the jaxtyping hook needs them), and no array is annotated without a
  dtype and shape (a bare ``jax.Array``, ``ArrayLike`` or ``np.ndarray``);
- the docstring has a summary line, an ``Args:`` section naming every parameter and,
  unless it returns ``None``, a ``Returns:`` (or ``Yields:``) section.

For every public class: a docstring, and shaped annotations on dataclass fields.

Docs coverage: every public name is rendered by a mkdocstrings ``::: identifier``
directive in ``docs/api/*.md``, either its own or its module's (a module directive
documents its ``__all__``, or the ``members`` listed in its options).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil
import re
import sys
import textwrap
import types
import typing
from collections.abc import Callable, Iterable
from pathlib import Path

import jax
import jaxtyping
import numpy as np
import pytest
import yaml
from jaxtyping import Array, ArrayLike, Float, PRNGKeyArray

PACKAGE = "jaxpbr"
REPO = Path(__file__).resolve().parents[1]
API_DOCS = REPO / "docs" / "api"

# Public functions that may take an option positionally: qualified name -> reason.
# Keep this short; every entry is a deviation from STYLE.md section 3.
POSITIONAL_OPTIONS_ALLOWED: dict[str, str] = {}

# Public modules that are programs rather than library API: they need no __all__, are
# not convention-checked and need no API page. Qualified name -> reason.
PROGRAM_MODULES: dict[str, str] = {
    "jaxpbr.demo": "the command-line program behind `make demo` (python -m)",
    "jaxpbr.cli": "the command-line renderer behind `python -m jaxpbr` (python -m)",
    "jaxpbr.__main__": "the entry point of `python -m jaxpbr`",
}

# Types that carry neither dtype nor shape (jaxtyping's Float[Array, "..."] etc. do),
# with the name a violation reports.
_UNSHAPED_ARRAY_TYPES: dict[type, str] = {jax.Array: "jax.Array", np.ndarray: "ndarray"}

_BANNED_PARAMETER_NAMES = {
    "roughness": "ambiguous: use perceptual_roughness (user-facing) or alpha (terms)",
}


# --------------------------------------------------------------------------------------
# Discovery


def public_modules(package: str = PACKAGE) -> list[types.ModuleType]:
    """The package and its public submodules, imported, programs excluded."""
    root = importlib.import_module(package)
    modules = [root]
    for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}."):
        parts = info.name.split(".")
        if any(part.startswith("_") for part in parts) or info.name in PROGRAM_MODULES:
            continue
        modules.append(importlib.import_module(info.name))
    return modules


def public_names(modules: Iterable[types.ModuleType]) -> dict[str, object]:
    """Qualified name -> object for every name in each module's ``__all__``."""
    names: dict[str, object] = {}
    for module in modules:
        for name in getattr(module, "__all__", ()):
            names[f"{module.__name__}.{name}"] = getattr(module, name, _MISSING)
    return names


_MISSING = object()


def _is_own(obj: object, package: str = PACKAGE) -> bool:
    """Whether ``obj`` is defined in ``package``, not re-exported from elsewhere."""
    module = getattr(inspect.unwrap(obj), "__module__", None)
    return module is not None and (
        module == package or module.startswith(f"{package}.")
    )


def _api() -> dict[str, object]:
    return public_names(public_modules())


def _api_of_kind(predicate: Callable[[object], bool]) -> list[tuple[str, object]]:
    # Re-exports appear under several qualified names; check each object once, under
    # the name of the module that defines it when that is public.
    by_id: dict[int, tuple[str, object]] = {}
    for qualname, obj in _api().items():
        if obj is _MISSING or not predicate(obj) or not _is_own(obj):
            continue
        defining = f"{inspect.unwrap(obj).__module__}.{qualname.rsplit('.', 1)[1]}"
        if id(obj) not in by_id or qualname == defining:
            by_id[id(obj)] = (qualname, obj)
    return sorted(by_id.values(), key=lambda item: item[0])


def _is_function(obj: object) -> bool:
    return callable(obj) and not inspect.isclass(obj)


def _params(predicate: Callable[[object], bool]) -> list[object]:
    return [pytest.param(q, obj, id=q) for q, obj in _api_of_kind(predicate)]


# --------------------------------------------------------------------------------------
# Checkers: each returns a list of human-readable violations (empty when clean).


def _unshaped(hint: object) -> list[str]:
    """Array types inside ``hint`` that have no jaxtyping dtype and shape."""
    if isinstance(hint, type) and issubclass(hint, jaxtyping.AbstractArray):
        return []
    if isinstance(hint, type):
        for array_type, name in _UNSHAPED_ARRAY_TYPES.items():
            if issubclass(hint, array_type):
                return [name]
    found: list[str] = []
    for arg in typing.get_args(hint):
        found.extend(_unshaped(arg))
    return found


def _docstring_section(doc: str, title: str) -> str | None:
    """The body of a Google-style section ``title:``, or None when absent."""
    match = re.search(rf"^(\s*){title}:\s*$", doc, flags=re.MULTILINE)
    if match is None:
        return None
    indent = len(match.group(1))
    body: list[str] = []
    for line in doc[match.end() :].splitlines()[1:]:
        if line.strip() and len(line) - len(line.lstrip()) <= indent:
            break
        body.append(line)
    return "\n".join(body)


def check_function(func: Callable[..., object], qualname: str) -> list[str]:
    """Violations of the public-function conventions by ``func``."""
    problems: list[str] = []
    target = inspect.unwrap(func)
    try:
        signature = inspect.signature(target)
    except (TypeError, ValueError) as error:
        return [f"has no inspectable signature ({error})"]
    params = list(signature.parameters.values())

    for index, param in enumerate(params):
        if param.name in _BANNED_PARAMETER_NAMES:
            problems.append(
                f"parameter {param.name!r} is banned: "
                f"{_BANNED_PARAMETER_NAMES[param.name]}"
            )
        if param.name == "key" and index != 0:
            problems.append("parameter 'key' (a PRNG key) must come first")
        if (
            param.default is not inspect.Parameter.empty
            and param.kind
            in (
                inspect.Parameter.POSITIONAL_ONLY,
                inspect.Parameter.POSITIONAL_OR_KEYWORD,
            )
            and qualname not in POSITIONAL_OPTIONS_ALLOWED
        ):
            problems.append(
                f"option {param.name!r} has a default but is not keyword-only "
                "(put it after `*`)"
            )
        if param.annotation is inspect.Parameter.empty:
            problems.append(f"parameter {param.name!r} is not annotated")
    if signature.return_annotation is inspect.Signature.empty:
        problems.append("the return value is not annotated")

    try:
        hints = typing.get_type_hints(target, include_extras=True)
    except Exception as error:  # NameError, TypeError, ... from evaluating strings.
        problems.append(f"annotations do not resolve at run time ({error!r})")
        hints = {}
    for name, hint in hints.items():
        for bare in _unshaped(hint):
            where = "the return value" if name == "return" else f"parameter {name!r}"
            problems.append(
                f"{where} is annotated with {bare} without dtype and shape "
                '(use e.g. Float[Array, "*batch 3"])'
            )

    doc = inspect.getdoc(target)
    if not doc or not doc.strip():
        problems.append("has no docstring")
        return problems
    documented = [p for p in params if p.name not in ("self", "cls")]
    if documented:
        args = _docstring_section(doc, "Args")
        if args is None:
            problems.append("docstring has no 'Args:' section")
        else:
            for param in documented:
                star = {
                    inspect.Parameter.VAR_POSITIONAL: r"\*",
                    inspect.Parameter.VAR_KEYWORD: r"\*\*",
                }.get(param.kind, "")
                if not re.search(
                    rf"^\s*{star}{re.escape(param.name)}\b[^:\n]*:", args, re.MULTILINE
                ):
                    problems.append(
                        f"docstring 'Args:' does not describe {param.name!r}"
                    )
    returns_none = hints.get("return", signature.return_annotation) in (
        None,
        type(None),
        "None",
    )
    if not returns_none and not (
        _docstring_section(doc, "Returns") is not None
        or _docstring_section(doc, "Yields") is not None
    ):
        problems.append("docstring has no 'Returns:' section")
    return problems


def check_class(cls: type, qualname: str) -> list[str]:
    """Violations of the public-class conventions by ``cls``."""
    del qualname
    problems: list[str] = []
    doc = cls.__dict__.get("__doc__")
    if (
        not doc
        or not doc.strip()
        or (dataclasses.is_dataclass(cls) and doc.startswith(f"{cls.__name__}("))
    ):
        problems.append("has no docstring")
    if dataclasses.is_dataclass(cls):
        try:
            hints = typing.get_type_hints(cls, include_extras=True)
        except Exception as error:
            return [*problems, f"field annotations do not resolve ({error!r})"]
        for field in dataclasses.fields(cls):
            if field.name in _BANNED_PARAMETER_NAMES:
                problems.append(
                    f"field {field.name!r} is banned: "
                    f"{_BANNED_PARAMETER_NAMES[field.name]}"
                )
            for bare in _unshaped(hints.get(field.name)):
                problems.append(
                    f"field {field.name!r} is annotated with {bare} without dtype "
                    "and shape"
                )
    return problems


# --------------------------------------------------------------------------------------
# Docs coverage

_DIRECTIVE = re.compile(r"^:::[ \t]+(?P<ident>[\w.]+)[ \t]*$")


def _resolve(ident: str) -> tuple[types.ModuleType | None, object]:
    """Import ``ident``: (None, module) for a module, (module, obj) for a member."""
    try:
        return None, importlib.import_module(ident)
    except ModuleNotFoundError:
        pass
    module_name, _, attr = ident.rpartition(".")
    module = importlib.import_module(module_name)  # raises if unknown
    if not hasattr(module, attr):
        raise AttributeError(f"{module_name} has no attribute {attr!r}")
    return module, getattr(module, attr)


def _directives(text: str) -> Iterable[tuple[str, dict[str, object]]]:
    """(identifier, options) for each ``::: identifier`` directive in Markdown."""
    lines = text.splitlines()
    for index, line in enumerate(lines):
        match = _DIRECTIVE.match(line)
        if match is None:
            continue
        block: list[str] = []
        for follow in lines[index + 1 :]:
            if follow.strip() and not follow.startswith((" ", "\t")):
                break
            block.append(follow)
        config = yaml.safe_load(textwrap.dedent("\n".join(block))) or {}
        options = config.get("options", {}) if isinstance(config, dict) else {}
        yield match.group("ident"), options or {}


def documented_names(docs_dir: Path) -> tuple[set[tuple[str, int]], list[str]]:
    """What the API pages render, as {(name, id(object))}, and unresolved directives."""
    documented: set[tuple[str, int]] = set()
    errors: list[str] = []
    for page in sorted(docs_dir.glob("*.md")):
        for ident, options in _directives(page.read_text(encoding="utf-8")):
            try:
                parent, obj = _resolve(ident)
            except (ImportError, AttributeError) as error:
                errors.append(f"{page.name}: '::: {ident}' does not resolve ({error})")
                continue
            if parent is not None:  # A single object.
                documented.add((ident.rpartition(".")[2], id(obj)))
                continue
            assert isinstance(obj, types.ModuleType)
            documented.add((ident.rpartition(".")[2], id(obj)))
            members = options.get("members")
            if members is False:
                names: Iterable[str] = ()
            elif isinstance(members, list):
                names = [str(m) for m in members]
            else:
                names = getattr(
                    obj, "__all__", [n for n in vars(obj) if not n.startswith("_")]
                )
            for name in names:
                if hasattr(obj, name):
                    documented.add((name, id(getattr(obj, name))))
    return documented, errors


def missing_from_docs(api: dict[str, object], docs_dir: Path) -> list[str]:
    """Public names that no API page renders, then directives that do not resolve."""
    documented, errors = documented_names(docs_dir)
    missing = [
        qualname
        for qualname, obj in sorted(api.items())
        if (qualname.rpartition(".")[2], id(obj)) not in documented
    ]
    return missing + errors


# --------------------------------------------------------------------------------------
# The checks on jaxpbr


def test_public_modules_define_all() -> None:
    without = [m.__name__ for m in public_modules() if not hasattr(m, "__all__")]
    assert not without, f"public modules without __all__: {without}"


def test_public_api_is_not_empty() -> None:
    exported = getattr(importlib.import_module(PACKAGE), "__all__", ())
    assert exported, f"{PACKAGE}.__all__ is missing or empty"


def test_all_entries_exist() -> None:
    missing = [name for name, obj in _api().items() if obj is _MISSING]
    assert not missing, f"names listed in __all__ but not defined: {missing}"


@pytest.mark.parametrize(("qualname", "func"), _params(_is_function))
def test_public_function_conventions(
    qualname: str, func: Callable[..., object]
) -> None:
    problems = check_function(func, qualname)
    assert not problems, f"{qualname}:\n  " + "\n  ".join(problems)


@pytest.mark.parametrize(("qualname", "cls"), _params(inspect.isclass))
def test_public_class_conventions(qualname: str, cls: type) -> None:
    problems = check_class(cls, qualname)
    assert not problems, f"{qualname}:\n  " + "\n  ".join(problems)


def test_allowlists_name_existing_objects() -> None:
    api = _api()
    stale = [name for name in POSITIONAL_OPTIONS_ALLOWED if name not in api]
    assert not stale, f"POSITIONAL_OPTIONS_ALLOWED names unknown functions: {stale}"


def test_docs_cover_public_api() -> None:
    assert API_DOCS.is_dir(), f"{API_DOCS} is missing"
    missing = missing_from_docs(_api(), API_DOCS)
    assert not missing, (
        "public names not rendered by any '::: identifier' directive in docs/api/*.md "
        "(add them, or their module, to an API page):\n  " + "\n  ".join(missing)
    )


def test_jaxtyping_hook_instruments_jaxpbr(pytestconfig: pytest.Config) -> None:
    # The hook (pyproject addopts) swaps the loader of every jaxpbr module for one
    # that adds @jaxtyped(typechecker=beartype) to each function. An editable install
    # served by an import hook instead of a path, or the package being imported
    # before pytest starts, would silently disable all runtime shape checks.
    packages = pytestconfig.getoption("jaxtyping_packages")
    assert packages and PACKAGE in packages.split(","), packages
    modules = [sys.modules[PACKAGE], *public_modules()[1:]]
    loaders = {m.__name__: type(m.__spec__.loader).__name__ for m in modules}
    plain = [name for name, loader in loaders.items() if loader != "_JaxtypingLoader"]
    assert not plain, f"modules not instrumented by jaxtyping: {plain} ({loaders})"


# --------------------------------------------------------------------------------------
# Self-tests: each checker must flag a known violation.


def _good(
    key: PRNGKeyArray,
    n: Float[Array, "*batch 3"],
    *,
    alpha: float = 0.5,
) -> Float[Array, " *batch"]:
    """Do nothing in a conforming way.

    Args:
        key: A PRNG key.
        n: Normals.
        alpha: Roughness, squared.

    Returns:
        The first component.
    """
    del key, alpha
    return n[..., 0]


def _positional_option(
    n: Float[Array, "*batch 3"], alpha: float = 0.5
) -> Float[Array, " *batch"]:
    """Take an option positionally.

    Args:
        n: Normals.
        alpha: Roughness, squared.

    Returns:
        The first component.
    """
    return n[..., 0] * alpha


def _key_second(n: Float[Array, "*batch 3"], key: Array) -> Float[Array, " *batch"]:
    """Take the key second.

    Args:
        n: Normals.
        key: A PRNG key.

    Returns:
        The first component.
    """
    del key
    return n[..., 0]


def _unannotated(n, *, roughness: float = 0.5):
    """Leave annotations out and use the banned name.

    Args:
        n: Normals.
        roughness: Ambiguous.

    Returns:
        The first component.
    """
    return n[..., 0] * roughness


def _unshaped_arrays(n: Array, v: ArrayLike) -> np.ndarray:
    """Annotate arrays without shapes.

    Args:
        n: Normals.
        v: Views.

    Returns:
        Nothing useful.
    """
    return np.asarray(n) + np.asarray(v)


def _no_sections(n: Float[Array, "*batch 3"]) -> Float[Array, " *batch"]:
    """Document nothing beyond the summary."""
    return n[..., 0]


def _undescribed(
    n: Float[Array, "*batch 3"], *, alpha: float = 0.5
) -> Float[Array, " *batch"]:
    """Describe one of two arguments.

    Args:
        n: Normals.

    Returns:
        The first component.
    """
    return n[..., 0] * alpha


def test_checker_accepts_conforming_function() -> None:
    assert check_function(_good, "_good") == []
    assert check_function(jax.jit(_good), "_good") == []


@pytest.mark.parametrize(
    ("func", "expected"),
    [
        (_positional_option, ["option 'alpha' has a default but is not keyword-only"]),
        (_key_second, ["parameter 'key' (a PRNG key) must come first"]),
        (
            _unannotated,
            [
                "parameter 'roughness' is banned",
                "parameter 'n' is not annotated",
                "the return value is not annotated",
            ],
        ),
        (
            _unshaped_arrays,
            [
                "parameter 'n' is annotated with jax.Array",
                "parameter 'v' is annotated with jax.Array",
                "the return value is annotated with ndarray",
            ],
        ),
        (_no_sections, ["docstring has no 'Args:' section", "no 'Returns:' section"]),
        (_undescribed, ["docstring 'Args:' does not describe 'alpha'"]),
    ],
    ids=lambda x: getattr(x, "__name__", ""),
)
def test_checker_flags_violation(
    func: Callable[..., object], expected: list[str]
) -> None:
    problems = check_function(func, func.__name__)
    for text in expected:
        assert any(text in p for p in problems), (text, problems)


def test_checker_flags_class_without_docstring_and_unshaped_field() -> None:
    @dataclasses.dataclass(frozen=True)
    class Bad:
        base_color: Array
        roughness: float

    problems = check_class(Bad, "Bad")
    assert "has no docstring" in problems
    assert any("field 'base_color' is annotated with jax.Array" in p for p in problems)
    assert any("field 'roughness' is banned" in p for p in problems)

    @dataclasses.dataclass(frozen=True)
    class Good:
        """A conforming pytree value."""

        base_color: Float[Array, "*batch 3"]

    assert check_class(Good, "Good") == []


def test_docs_coverage_flags_missing_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fake = types.ModuleType("_fake_docs_module")
    fake.__all__ = ["shown", "listed", "hidden"]
    fake.shown = lambda: None
    fake.listed = lambda: None
    fake.hidden = lambda: None
    monkeypatch.setitem(sys.modules, "_fake_docs_module", fake)
    api = public_names([fake])

    (tmp_path / "all.md").write_text("# API\n\n::: _fake_docs_module\n")
    assert missing_from_docs(api, tmp_path) == []

    (tmp_path / "all.md").write_text(
        "# API\n\n"
        "::: _fake_docs_module\n"
        "    options:\n"
        "      members:\n"
        "        - shown\n"
        "\n"
        "::: _fake_docs_module.listed\n"
        "\n"
        "::: _fake_docs_module.absent\n"
    )
    missing = missing_from_docs(api, tmp_path)
    assert missing[0] == "_fake_docs_module.hidden"
    assert (
        len(missing) == 2
        and "'::: _fake_docs_module.absent' does not resolve" in (missing[1])
    )
