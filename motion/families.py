"""Which 1-D law a move follows along its path (pure): the snap-limited family
(trapezoid, jerk, snap: blendable piecewise profiles) or a point-to-point law from the
other sources (poly5, poly7, poly9; hermite3 with its K, spelled ``hermite3`` or
``hermite3:K``).  One name everywhere a profile is chosen: the machine file, the run,
the program's ``(PROFILE,…)`` comment, rapids separately.
"""
from __future__ import annotations

from motion.hermite import DEFAULT_K, HermiteProfile, plan_hermite3
from motion.laws import LAWS, ORDER as LAW_ORDER, LawProfile, plan_law
from motion.profiles import ORDERS, InfeasibleProfile, Limits, Profile, plan_profile

NAMES = (*ORDERS, *LAWS, "hermite3")
HELP = "trapezoid | jerk | snap | poly5 | poly7 | poly9 | hermite3[:K]"


def parse(name: str) -> tuple[str, float | None]:
    """(family, K) of a profile name; raises ValueError naming the choices."""
    family, sep, k = str(name).partition(":")
    if family not in NAMES or (sep and family != "hermite3"):
        raise ValueError(f"unknown profile {name!r} (one of {HELP})")
    if family != "hermite3":
        return family, None
    try:
        K = float(k) if sep else DEFAULT_K
    except ValueError:
        raise ValueError(f"profile {name!r}: K must be a number") from None
    if not 3 <= K <= 12:
        raise ValueError(f"profile {name!r}: K must lie in [3, 12] (equal thirds)")
    return family, K


def validate(name: str) -> str:
    """``name`` if it is a profile name (for argparse and the configuration)."""
    parse(name)
    return name


def order_of(name: str) -> int:
    """How many derivatives the law bounds (2: v, a; 3: and jerk; 4: and snap)."""
    family, K = parse(name)
    if family in ORDERS:
        return ORDERS[family]
    if family in LAWS:
        return LAW_ORDER[family]
    return 3 if K > 3 else 2


def point_to_point(name: str) -> bool:
    """A rest-to-rest law: its moves are never blended (exact stop at each)."""
    return parse(name)[0] not in ORDERS


def plan_1d(name: str, length: float, limits: Limits
            ) -> Profile | LawProfile | HermiteProfile:
    """The law ``name`` over ``length`` at its shortest duration within ``limits``."""
    try:
        family, K = parse(name)
    except ValueError as exc:
        raise InfeasibleProfile(str(exc)) from None
    if family in ORDERS:
        return plan_profile(ORDERS[family], length, limits)
    if family in LAWS:
        return plan_law(family, length, limits)
    return plan_hermite3(length, limits, K)


def name_of(profile) -> str:
    """The profile name a planned 1-D profile was made by (its message's ``law``)."""
    if isinstance(profile, LawProfile):
        return profile.law
    if isinstance(profile, HermiteProfile):
        return f"hermite3:{profile.K:g}"
    return {v: k for k, v in ORDERS.items()}[profile.order]


def from_rows(name: str, order: int, durations, rows, periods: dict, bound: str):
    """A 1-D profile rebuilt from its message fields (exact floats)."""
    from motion.profiles import profile_from_pieces
    family, K = parse(name) if name else ("", None)
    if family in LAWS:
        return LawProfile(family, float(rows[0][0]), float(durations[0]), bound)
    if family == "hermite3":
        return HermiteProfile.from_rows(rows, float(periods.get("K", K)), bound)
    return profile_from_pieces(order, durations, rows, periods, bound)
