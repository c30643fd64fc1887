"""The scikit-learn parameter protocol of cvxlspi's estimators: ``get_params``, ``set_params``, ``repr``."""

from __future__ import annotations

import inspect

__all__ = ["ParamsMixin"]


class ParamsMixin:
    """``get_params``/``set_params`` and a ``repr`` of the non-default parameters, read from ``__init__``.

    As in scikit-learn, ``__init__`` only stores its keyword arguments under their own names.
    """

    @classmethod
    def _param_names(cls) -> list[str]:
        return [p for p in inspect.signature(cls.__init__).parameters if p != "self"]

    def get_params(self, deep: bool = True) -> dict:
        """Constructor parameters (scikit-learn convention)."""
        return {k: getattr(self, k) for k in self._param_names()}

    def set_params(self, **params) -> ParamsMixin:
        """Set constructor parameters; unknown names raise ``ValueError``. Returns self."""
        valid = self._param_names()
        for k, v in params.items():
            if k not in valid:
                raise ValueError(f"invalid parameter {k!r} for {type(self).__name__}; valid parameters: {valid}")
            setattr(self, k, v)
        return self

    def __repr__(self) -> str:
        defaults = {k: p.default for k, p in inspect.signature(type(self).__init__).parameters.items() if k != "self"}
        parts = [repr(self.basis)]
        for k, d in defaults.items():
            v = getattr(self, k)
            same = v is d or (isinstance(v, (str, int, float, bool, type(None))) and type(v) is type(d) and v == d)
            if k != "basis" and not same:
                parts.append(f"{k}={v!r}")
        return f"{type(self).__name__}({', '.join(parts)})"
