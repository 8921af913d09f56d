"""Findings as data: a warning, a note or a refusal's advice with the quantities it states and
its fix as option -> value, rendered in the words of whoever reads it from this one place
(Python names keyword arguments, the command line its flags).

A :class:`Finding` is a ``str`` (its Python wording), so ``r.warnings`` reads as text and is
written to result files as text; ``finding.kind``, ``.code``, ``.quantities`` and ``.fixes`` are
the data, ``in_words(finding, "cli")`` the command line's wording.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Fix", "Finding", "in_words", "refusal", "ANYWAY", "AUDIENCES", "KINDS"]

AUDIENCES = ("python", "cli")
KINDS = ("warning", "note", "refusal")

#: Options whose command-line form is not ``--name value``: (option, value) -> the flag's
#: words (``{value}`` for the value), value None for any value of that option.
_CLI_FORMS = {
    ("check_plausibility", False): "--no-plausibility",
    ("noise", "estimate"): "leave out --noise (the noise is then estimated)",
}
#: ... and the same for Python where the option is not one keyword.
_PYTHON_FORMS = {
    ("noise", "estimate"): "give cov_<pose>='estimate' for each pose whose noise is not known",
}


@dataclass(frozen=True)
class Fix:
    """A fix: pass ``value`` for the option ``option`` (a keyword of the public calls; ``...``:
    a larger or other value of the user's choosing).  ``python`` / ``cli``: the words where the
    fix is not the plain ``option=value`` / ``--option value`` (a structured value, say)."""

    option: str
    value: Any
    python: str | None = None
    cli: str | None = None

    def words(self, audience: str = "python") -> str:
        if audience not in AUDIENCES:
            raise ValueError(f"audience must be one of {AUDIENCES}, got {audience!r}")
        own = self.python if audience == "python" else self.cli
        if own is not None:
            return own
        forms = _PYTHON_FORMS if audience == "python" else _CLI_FORMS
        if not isinstance(self.value, (dict, list)) and (self.option, self.value) in forms:
            return forms[(self.option, self.value)].format(value=self.value)
        if audience == "python":
            return self.option if self.value is ... else f"{self.option}={self.value!r}"
        flag = "--" + self.option.replace("_", "-")
        return flag if self.value is ... or self.value is True else f"{flag} {self.value}"


class Finding(str):
    """A warning, note or refusal's text (the ``str``, in Python's words) with its data.

    Parameters
    ----------
    template : the text, with ``{fix}`` (the first fix) or ``{fix0}``, ``{fix1}``, ... where
        the fixes are named and ``{name}`` / ``{name:.3g}`` for the quantities
    kind : "warning", "note" or "refusal"
    code : a short stable name of the finding (e.g. "noise-too-small"), for programs
    fixes : the options that fix it, in the order the template names them
    **quantities : the numbers and names the text states
    """

    kind: str
    code: str
    template: str
    fixes: tuple
    quantities: dict

    def __new__(cls, template: str, *, kind: str, code: str, fixes: tuple = (), **quantities: Any) -> "Finding":
        if kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
        obj = super().__new__(cls, _render(template, tuple(fixes), quantities, "python"))
        obj.kind, obj.code, obj.template, obj.fixes, obj.quantities = kind, code, template, tuple(fixes), quantities
        return obj

    def __getnewargs_ex__(self) -> tuple:                  # pickles as itself (process pools, Dask)
        return (self.template,), {"kind": self.kind, "code": self.code, "fixes": self.fixes, **self.quantities}

    def words(self, audience: str = "python") -> str:
        """The text as ``audience`` ("python" or "cli") reads it."""
        return _render(self.template, self.fixes, self.quantities, audience)


#: The fix of every implausible-data refusal: the check switched off.
ANYWAY = Fix("check_plausibility", False)


def refusal(template: str, code: str, *fixes: Fix, **quantities) -> Finding:
    """A refusal's message (kind "refusal")."""
    return Finding(template, kind="refusal", code=code, fixes=fixes, **quantities)


def _render(template: str, fixes: tuple, quantities: dict, audience: str) -> str:
    """The template with its fixes and quantities in ``audience``'s words (a quantity that is a
    Finding itself, a mistake's fix inside a refusal say, in the same words)."""
    named = {f"fix{i}": f.words(audience) for i, f in enumerate(fixes)}
    if fixes:
        named["fix"] = named["fix0"]
    values = {k: v.words(audience) if isinstance(v, Finding) else v for k, v in quantities.items()}
    return template.format(**values, **named)


def in_words(text: str, audience: str = "python") -> str:
    """``text`` as ``audience`` reads it: a Finding's own rendering, any other text as it is."""
    return text.words(audience) if isinstance(text, Finding) else str(text)
