"""One table of the loop's signals: names, units and labels.

Every figure, table and command takes units and labels from here, so a
signal is described once.
"""

from __future__ import annotations

__all__ = [
    "METRIC_NAMES",
    "METRIC_SIGNALS",
    "METRIC_UNITS",
    "METRICS",
    "SIGNAL_UNITS",
    "metric_label",
]

#: Integrated signals and the Table 3 key of each integral.
METRIC_SIGNALS = ("q1", "q2", "q3", "tau_R", "tau_L")
METRIC_NAMES = ("int_q1_sq", "int_q2_sq", "int_q3_sq", "int_tauR_sq", "int_tauL_sq")

#: Table 3's integrals: plain-text label, short label, math label, unit (plain), unit (pretty).
METRICS = {
    "int_q1_sq": ("int q1^2 dt", "q1^2", "∫q1² dt", "m^2 s", "m² s"),
    "int_q2_sq": ("int q2^2 dt", "q2^2", "∫q2² dt", "m^2 s", "m² s"),
    "int_q3_sq": ("int q3^2 dt", "q3^2", "∫q3² dt", "rad^2 s", "rad² s"),
    "int_tauR_sq": ("int tauR^2 dt", "tauR^2", "∫τR² dt", "N^2 m^2 s", "N² m² s"),
    "int_tauL_sq": ("int tauL^2 dt", "tauL^2", "∫τL² dt", "N^2 m^2 s", "N² m² s"),
}
METRIC_UNITS = tuple(METRICS[m][3] for m in METRIC_NAMES)

_FORMS = {"text": 0, "short": 1, "math": 2}


def metric_label(name: str, form: str = "text") -> str:
    """A Table 3 integral's label: ``"text"`` (``int q1^2 dt``), ``"short"``
    (``q1^2``) or ``"math"`` (``∫q1² dt``)."""
    return METRICS[name][_FORMS[form]]


#: Units of the closed loop's signals (for axis labels).
SIGNAL_UNITS = {
    **dict.fromkeys(("x", "y", "xr", "yr", "q1", "q2", "s1"), "m"),
    **dict.fromkeys(("psi", "psir", "q3", "s2"), "rad"),
    **dict.fromkeys(("v", "vr", "v_d", "s_v", "K1"), "m/s"),
    **dict.fromkeys(("psidot", "psidot_r", "psidot_d", "s_psidot", "K2"), "rad/s"),
    **dict.fromkeys(("v_dot", "vr_dot", "v_d_dot", "sdot_v", "K_v"), "m/s²"),
    **dict.fromkeys(("psidot_dot", "psidot_r_dot", "psidot_d_dot", "sdot_psidot"), "rad/s²"),
    "K_psidot": "rad/s²",
    "vr_ddot": "m/s³",
    **dict.fromkeys(
        ("tau_R", "tau_L", "tau_R_cmd", "tau_L_cmd", "U1", "U2")
        + ("u1_U1", "u1_U2", "u2_U1", "u2_U2"),
        "N m",
    ),
    "mu": "-",
    **{m: METRICS[m][4] for m in METRIC_NAMES},
    "psir_int": "rad",
}
