"""numpydoc check of the public API's docstrings (as skglm and celer run in their CI).

Every public class, function and method of the public modules has a docstring with a
one-line summary; a documented parameter must exist; every parameter of a public function
is documented. (Dataclass fields are documented as Attributes, which numpydoc's PR01 would
count as missing parameters, so PR01 is checked on functions only.)
"""

import importlib
import inspect

import pytest

validate = pytest.importorskip("numpydoc.validate").validate

PUBLIC_MODULES = [
    "solvers",
    "solvers.path",
    "solvers.testing",
    "cvxlspi",
    "cvxlspi.bases",
    "cvxlspi.lqr",
    "cvxlspi.evaluation",
    "cvxlspi.policies",
    "cvxlspi.transitions",
    "cvxlspi.greedy",
    "cvxlspi.io",
    "cvxlspi.model_selection",
    "cvxlspi.loop",
    "cvxlspi.lam_selection",
    "cvxlspi.persistence",
    "cvxlspi.policy_iteration",
]
EVERYWHERE = {"GL08", "SS01", "PR02"}  # no docstring, no summary, a documented parameter that does not exist
FUNCTIONS = EVERYWHERE | {"PR01"}  # plus: every parameter documented


def _public_objects():
    seen = {}
    for name in PUBLIC_MODULES:
        try:
            mod = importlib.import_module(name)
        except ImportError:  # an optional module whose extra is not installed
            continue
        for attr in getattr(mod, "__all__", []):
            obj = getattr(mod, attr)
            if not (inspect.isclass(obj) or inspect.isfunction(obj)) or not obj.__module__.startswith(("solvers", "cvxlspi")):
                continue
            qual = f"{obj.__module__}.{obj.__qualname__}"
            seen[qual] = FUNCTIONS if inspect.isfunction(obj) else EVERYWHERE
            if inspect.isclass(obj):
                for key, member in vars(obj).items():
                    if not key.startswith("_") and inspect.isfunction(member):
                        seen[f"{qual}.{key}"] = EVERYWHERE
    return sorted(seen.items())


OBJECTS = _public_objects()


def test_the_public_api_is_found():
    names = {qual.rsplit(".", 1)[-1] for qual, _ in OBJECTS}
    assert {"solve", "Solution", "WeightedSqrtLasso", "LSPI", "Transitions", "collect", "LQR"} <= names


@pytest.mark.parametrize("qualname,checks", OBJECTS, ids=[q for q, _ in OBJECTS])
def test_numpydoc(qualname, checks):
    errors = [f"{code}: {msg}" for code, msg in validate(qualname)["errors"] if code in checks]
    assert errors == [], f"{qualname}: " + "; ".join(errors)
