"""Quality verdicts of calibrations: whether a result can be trusted, and why not.

Every calibration result carries a :class:`Verdict`: ``"ok"``, ``"weak"`` (usable, with a
reason to check it) or ``"failed"`` (the recording cannot determine the result: do not use it),
with the reasons and what to do. The thresholds are module constants of each calibration,
documented there and in the README, and tested on the reference recordings (the good ones pass)
and spoiled versions of them (which fail)."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Verdict", "OK", "WEAK", "FAILED", "judge", "grade"]

OK, WEAK, FAILED = "ok", "weak", "failed"
_RANK = {OK: 0, WEAK: 1, FAILED: 2}


@dataclass(frozen=True)
class Verdict:
    """``status`` "ok" | "weak" | "failed"; ``reasons`` why it is not ok (empty when ok);
    ``advice`` what to do about it; ``measures`` the figures the verdict was judged on."""

    status: str
    reasons: tuple = ()
    advice: str = ""
    measures: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def failed(self) -> bool:
        return self.status == FAILED

    def as_dict(self) -> dict:
        """The verdict as JSON-ready data (for reports)."""
        return {
            "status": self.status,
            "reasons": list(self.reasons),
            "advice": self.advice,
            "measures": {k: (float(v) if isinstance(v, (int, float)) else v) for k, v in self.measures.items()},
        }

    def line(self) -> str:
        """One line for a printed summary."""
        if self.ok:
            return "verdict: ok"
        return f"verdict: {self.status}: " + "; ".join(self.reasons) + (f" ({self.advice})" if self.advice else "")

    def __repr__(self) -> str:
        text = f"Verdict({self.status!r}, reasons={list(self.reasons)!r})"
        return text if len(text) < 400 else text[:395] + "...)"


def judge(checks, advice: dict | None = None, measures: dict | None = None) -> Verdict:
    """The verdict of ``checks``, a list of ``(status, reason)`` for each thing found wrong (an
    empty list is ok). ``advice`` maps a status to what to do; the worst status wins."""
    worst = OK
    for status, _ in checks:
        worst = status if _RANK[status] > _RANK[worst] else worst
    reasons = tuple(r for s, r in sorted(checks, key=lambda c: -_RANK[c[0]]))
    return Verdict(worst, reasons, (advice or {}).get(worst, ""), dict(measures or {}))


def grade(
    value: float, failed: float, weak: float, failed_reason: str, weak_reason: str, high_is_bad: bool = False
) -> list:
    """The check of one measure against its two thresholds: ``[(FAILED, failed_reason)]`` past
    ``failed``, ``[(WEAK, weak_reason)]`` past ``weak``, else ``[]``; "past" is below (or above,
    with ``high_is_bad``)."""
    past = (lambda limit: value > limit) if high_is_bad else (lambda limit: value < limit)
    if past(failed):
        return [(FAILED, failed_reason)]
    if past(weak):
        return [(WEAK, weak_reason)]
    return []
