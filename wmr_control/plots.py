"""Figures of Section 3.3 (Figs 6–11) and of the sliding variables and gains."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

__all__ = ["FIGURE_NUMBERS", "scenario_figures"]

#: The paper's figure numbers for each scenario: paths+errors, velocity errors, torques.
FIGURE_NUMBERS = {"sim1": (6, 7, 8), "sim2": (9, 10, 11)}
STYLE = {
    "oasmc": {"color": "tab:blue", "label": "OASMC"},
    "asmc": {"color": "tab:red", "label": "ASMC"},
}


def _style(name: str) -> dict:
    return STYLE.get(name, {"label": name})


def scenario_figures(results: Mapping, scenario: str, out_dir: str | Path) -> list[Path]:
    """Write the figures of one scenario as PNG files.

    Parameters
    ----------
    results : dict
        ``{controller name: SimulationResult}`` for the scenario.
    scenario : str
        ``"sim1"`` or ``"sim2"`` (for the paper's figure numbers) or any name.
    out_dir : path

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    f_paths, f_vel, f_tau = FIGURE_NUMBERS.get(scenario, ("a", "b", "c"))
    written = []
    any_res = next(iter(results.values()))

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    axes[0].plot(any_res["xr"], any_res["yr"], "k--", lw=1.2, label="reference")
    for name, res in results.items():
        axes[0].plot(res["x"], res["y"], lw=1.2, **_style(name))
    axes[0].set(xlabel="x (m)", ylabel="y (m)", title=f"Fig. {f_paths}a: paths", aspect="equal")
    axes[0].legend()
    for name, res in results.items():
        st = _style(name)
        for q, ls in (("q1", "-"), ("q2", "--"), ("q3", ":")):
            axes[1].plot(
                res.time, res[q], ls, color=st.get("color"), lw=1.0, label=f"{q} {st['label']}"
            )
    axes[1].set(
        xlabel="t (s)", ylabel="q1, q2 (m); q3 (rad)", title=f"Fig. {f_paths}b: posture errors"
    )
    axes[1].legend(fontsize=7, ncol=2)
    written.append(_save(fig, out / f"{scenario}_fig{f_paths}_paths_posture_errors.png"))

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for name, res in results.items():
        st = _style(name)
        axes[0].plot(res.time, res["v_d"] - res["v"], lw=1.0, **st)
        axes[1].plot(res.time, res["psidot_d"] - res["psidot"], lw=1.0, **st)
    axes[0].set(
        xlabel="t (s)", ylabel="v_d - v (m/s)", title=f"Fig. {f_vel}a: linear velocity error"
    )
    axes[1].set(
        xlabel="t (s)",
        ylabel="psidot_d - psidot (rad/s)",
        title=f"Fig. {f_vel}b: angular velocity error",
    )
    axes[0].legend()
    written.append(_save(fig, out / f"{scenario}_fig{f_vel}_velocity_errors.png"))

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for name, res in results.items():
        st = _style(name)
        axes[0].plot(res.time, res["tau_R"], lw=0.9, **st)
        axes[1].plot(res.time, res["tau_L"], lw=0.9, **st)
    axes[0].set(xlabel="t (s)", ylabel="tau_R (N m)", title=f"Fig. {f_tau}a: right wheel torque")
    axes[1].set(xlabel="t (s)", ylabel="tau_L (N m)", title=f"Fig. {f_tau}b: left wheel torque")
    axes[0].legend()
    written.append(_save(fig, out / f"{scenario}_fig{f_tau}_torques.png"))

    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
    panels = (
        (axes[0, 0], "kinematic sliding variables (57)", (("s1", "-"), ("s2", "--"))),
        (axes[0, 1], "kinematic adaptive gains (21)", (("K1", "-"), ("K2", "--"))),
        (axes[1, 0], "dynamic sliding variables", (("s_v", "-"), ("s_psidot", "--"))),
        (
            axes[1, 1],
            "dynamic adaptive gains (21)",
            (("mu", "-"), ("K_v", "-"), ("K_psidot", "--")),
        ),
    )
    for ax, title, signals in panels:
        for name, res in results.items():
            st = _style(name)
            for sig, ls in signals:
                if sig in res.signals:
                    ax.plot(
                        res.time,
                        res[sig],
                        ls,
                        lw=1.0,
                        color=st.get("color"),
                        label=f"{sig} {st['label']}",
                    )
        ax.set(title=title, xlabel="t (s)")
        ax.legend(fontsize=7)
    written.append(_save(fig, out / f"{scenario}_sliding_variables_gains.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path
