"""Write the API reference pages (``docs/api/*.rst``) from the public modules' ``__all__``.

Called from ``docs/conf.py`` at every build, so a name added to a module's ``__all__`` appears
in the reference without editing the docs. Each class or function is documented once, on the
page of the public module that defines it (for a private module such as ``solvers._problems``,
its nearest public parent); a page lists the names it re-exports with links to that page.
"""

from __future__ import annotations

import importlib
import inspect
from pathlib import Path

# the order of the reference; every module that tests/test_docstrings.py validates is here
MODULES = {
    "solvers": "Problems, solve(), the solver registry and the optimality certificate.",
    "solvers.path": "Warm-started λ paths.",
    "solvers.testing": "Conformance checks for your own solver.",
    "cvxlspi": "The package: the most used names, and the registration of the environments.",
    "cvxlspi.policy_iteration": "LSPI: policy iteration with convex evaluation steps.",
    "cvxlspi.loop": "The policy-iteration loop and its parts: records, improvement, the stop rule.",
    "cvxlspi.lam_selection": "How LSPI chooses λ: fixed, cross-validated per step, or by model return.",
    "cvxlspi.persistence": "Saving and loading models as strict JSON.",
    "cvxlspi.evaluation": "Evaluation steps: the linear systems of LSTD-Q and BRM as solvers problems.",
    "cvxlspi.bases": "Basis functions φ(s, a).",
    "cvxlspi.greedy": "The greedy (policy improvement) step.",
    "cvxlspi.policies": "Policies and roll-outs.",
    "cvxlspi.model_selection": "λ selection: the batch model and cross-validation by episode.",
    "cvxlspi.transitions": "Batches of transitions.",
    "cvxlspi.io": "Minari datasets in and out.",
    "cvxlspi.fitting": "Fit, save and evaluate a model from a batch (what the CLI runs).",
    "cvxlspi.lqr": "The exact discounted-LQR oracle.",
    "cvxlspi.envs": "Gymnasium environments.",
}


def _exporters(obj) -> list[str]:
    """The public modules whose ``__all__`` names ``obj``, in the order of :data:`MODULES`."""
    found = []
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        if any(getattr(module, n, None) is obj for n in getattr(module, "__all__", [])):
            found.append(module_name)
    return found


def home(obj) -> str | None:
    """The public module whose page documents ``obj``.

    The module that defines it when that is public; else (a private module such as
    ``solvers._problems``) its nearest public parent package when that exports it; else the
    first public module that exports it.
    """
    exporters = _exporters(obj)
    module = getattr(obj, "__module__", "") or ""
    parts = module.split(".")
    while parts:
        name = ".".join(parts)
        if name in exporters:
            return name
        parts.pop()
    return exporters[0] if exporters else None


def documented_objects() -> dict[str, dict[str, str]]:
    """``{module: {name: kind}}`` for every class or function named in the modules' ``__all__``."""
    pages: dict[str, dict[str, str]] = {m: {} for m in MODULES}
    for module_name in MODULES:
        module = importlib.import_module(module_name)
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            where = home(obj)
            if where is not None and name == obj.__name__:
                pages[where].setdefault(name, "class" if inspect.isclass(obj) else "func")
    return pages


def _page(module_name: str, summary: str, own: dict[str, str], reexported: list[tuple[str, str, str]]) -> str:
    title = f"``{module_name}``"
    lines = [title, "=" * len(title), "", summary, "", f".. automodule:: {module_name}", "   :no-members:", "",
             f".. currentmodule:: {module_name}", ""]
    if own:
        lines += [".. autosummary::", "   :toctree: generated", "   :nosignatures:", ""]
        lines += [f"   {name}" for name in sorted(own, key=str.lower)] + [""]
    if reexported:
        lines += ["Also available here", "-------------------", ""]
        lines += [f"- :{kind}:`{name} <{where}.{name}>` (documented in :mod:`{where}`)" for name, kind, where in reexported]
        lines += [""]
    return "\n".join(lines)


def main(out_dir: Path) -> list[Path]:
    """Write ``index.rst`` and one page per public module into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pages = documented_objects()
    written = []
    for module_name, summary in MODULES.items():
        module = importlib.import_module(module_name)
        reexported = []
        for name in getattr(module, "__all__", []):
            obj = getattr(module, name)
            where = home(obj) if (inspect.isclass(obj) or inspect.isfunction(obj)) else None
            if where is not None and where != module_name and name in pages[where]:
                reexported.append((name, "class" if inspect.isclass(obj) else "func", where))
        text = _page(module_name, summary, pages[module_name], reexported)
        written.append(_write(out_dir / f"{module_name}.rst", text))
    index = ["API reference", "=============", "",
             "Generated from the docstrings. ``solvers`` knows nothing of reinforcement learning; ``cvxlspi`` builds on it.",
             "", ".. toctree::", "   :maxdepth: 1", ""] + [f"   {m}" for m in MODULES] + [""]
    written.append(_write(out_dir / "index.rst", "\n".join(index)))
    return written


def _write(path: Path, text: str) -> Path:
    if not path.exists() or path.read_text(encoding="utf-8") != text:  # unchanged pages keep their mtime
        path.write_text(text, encoding="utf-8")
    return path
