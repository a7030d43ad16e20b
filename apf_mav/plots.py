"""Paper-style figures (Figs. 3-14) from a trajectory table: matplotlib, imported only here.

``plot_trajectory`` writes PNG files into a directory: the 3D trajectory with the
obstacles and waypoints (Figs. 3, 9), thrust (4, 10), bank (5, 11), flight-path angle
(6, 12), speed with the stall line (7, 13) and heading (8, 14), and a plan view.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from .core.airframe import Airframe
from .core.field import Obstacle
from .core.frames import alt_from_down
from .core.mission import Mission
from .core.traffic import Track
from .formats.trajectory import Row


def _pyplot():  # type: ignore[no-untyped-def]
    try:
        import matplotlib
    except ImportError:
        raise RuntimeError("plotting needs matplotlib: pip install 'apf-mav[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _outline(ob: Obstacle) -> tuple[list[float], list[float]]:
    """A wall's plan outline, closed: its polygon, or its circle (north, east)."""
    if ob.vertices:
        ring = list(ob.vertices) + [ob.vertices[0]]
        return [v[0] for v in ring], [v[1] for v in ring]
    u = [2.0 * math.pi * k / 40 for k in range(41)]
    return [ob.north_m + ob.radius_m * math.cos(a) for a in u], [ob.east_m + ob.radius_m * math.sin(a) for a in u]


def _top_alt(ob: Obstacle, ceiling_m: float) -> float:
    """The altitude an obstacle is drawn up to: its top, or for an unbounded column ``ceiling_m``."""
    if ob.shape == "keep-in":
        return ceiling_m
    if ob.shape in ("cylinder", "prism"):
        return min(-ob.down_m + ob.height_m, ceiling_m)
    return -ob.down_m + ob.radius_m


def _obstacle_surface(ob: Obstacle, floor_m: float, ceiling_m: float):  # type: ignore[no-untyped-def]
    """The surface to draw; walls between their base (no lower than ``floor_m``) and their top (no higher than
    ``ceiling_m``: a fence's column has neither)."""
    import numpy as np

    u = np.linspace(0.0, 2.0 * math.pi, 40)
    if ob.shape in ("cylinder", "prism"):
        on, oe = _outline(ob)
        base = max(-ob.down_m, floor_m)
        z = np.linspace(base, max(_top_alt(ob, ceiling_m), base), 8)
        nn, zz = np.meshgrid(np.array(on), z)
        ee, _ = np.meshgrid(np.array(oe), z)
        return nn, ee, zz
    top = math.pi / 2
    v = np.linspace(0.0, top, 12) if ob.shape == "hemisphere" else np.linspace(-top, top, 24)
    uu, vv = np.meshgrid(u, v)
    x = ob.north_m + ob.radius_m * np.cos(vv) * np.cos(uu)
    y = ob.east_m + ob.radius_m * np.cos(vv) * np.sin(uu)
    z = -ob.down_m + ob.radius_m * np.sin(vv)
    return x, y, z


def plot_trajectory(
    rows: Sequence[Row],
    out_dir: Path,
    *,
    airframe: Airframe,
    mission: Mission,
    obstacles: Sequence[Obstacle] = (),
    title: str = "",
    overlays: dict[str, Sequence[tuple[float, float]]] | None = None,
    intruders: Sequence[Track] = (),
) -> list[Path]:
    """Write the paper's figures as PNGs into ``out_dir``; returns the paths written.

    ``overlays`` maps a column name (e.g. ``bank_cmd_rad``) to extra (t, value) series
    drawn on that figure, for commanded-vs-logged comparisons.
    """
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    def col(name: str) -> list[float]:
        return [getattr(r, name) for r in rows]

    t = col("t_s")
    north, east, alt = col("north_m"), col("east_m"), col("alt_m")
    wps = mission.waypoints_ned
    written: list[Path] = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    # the paper plots x (north) and y (east) on the horizontal axes, z (altitude) up
    ax.plot(north, east, alt, lw=1.5, label="trajectory")
    ax.scatter(
        [w[0] for w in wps],
        [w[1] for w in wps],
        [alt_from_down(w[2]) for w in wps],
        c="r",
        marker="o",
        s=30,
        label="waypoints",
    )
    ax.scatter([north[0]], [east[0]], [alt[0]], c="g", marker="^", s=40, label="start")
    # unbounded columns and keep-in walls are drawn from 10 m below the lowest point flown or planned (or the
    # ground) to 10 m above the highest
    ceiling = max(alt + [alt_from_down(w[2]) for w in wps]) + 10.0
    floor = min(0.0, min(alt + [alt_from_down(w[2]) for w in wps]) - 10.0)
    for ob in obstacles:
        if ob.shape == "keep-in":
            on, oe = _outline(ob)
            ax.plot(on, oe, [min(alt)] * len(on), "r--", lw=0.8)
            continue
        x, y, z = _obstacle_surface(ob, floor, ceiling)
        ax.plot_surface(x, y, z, color="grey", alpha=0.4, linewidth=0)
    # the box spans what is drawn: the track, the waypoints and every obstacle (its extent on each axis)
    ob_n = [ob.north_m + k * ob.radius_m for ob in obstacles for k in (-1.0, 1.0)]
    ob_e = [ob.east_m + k * ob.radius_m for ob in obstacles for k in (-1.0, 1.0)]
    ob_alt = [_top_alt(ob, ceiling) for ob in obstacles]
    box, exaggeration = box_aspect(north + [w[0] for w in wps] + ob_n, east + [w[1] for w in wps] + ob_e,
                                   alt + [alt_from_down(w[2]) for w in wps] + ob_alt)  # fmt: skip
    ax.set_box_aspect(box)
    ax.set_xlabel("x = north (m)")
    ax.set_ylabel("y = east (m)")
    ax.set_zlabel("z = altitude (m)" if exaggeration == 1.0 else f"z = altitude (m), vertical x{exaggeration:g}")
    ax.set_title(title or "Generated trajectory")
    ax.legend(loc="upper left")
    written.append(_save(fig, out_dir / "trajectory_3d.png", plt))

    fig, ax = plt.subplots(figsize=(6.5, 6))
    ax.plot(east, north, lw=1.5)
    ax.plot([w[1] for w in wps], [w[0] for w in wps], "ro")
    for i, w in enumerate(wps):
        ax.annotate(str(i + 1), (w[1], w[0]), textcoords="offset points", xytext=(5, 5))
        ax.add_patch(plt.Circle((w[1], w[0]), mission.acceptance_radius_m, fill=False, color="r", lw=0.6))
    _plan_obstacles(ax, obstacles, plt)
    for k, tr in enumerate(intruders):  # each intruder's track over the flight, its place at the closest moment
        path = [tr.at(tt) for tt in t]
        ax.plot([q[1] for q in path], [q[0] for q in path], "--", color=f"C{k + 1}", lw=1.0,
                label=f"intruder {tr.ident}")
        k_min = min(range(len(t)), key=lambda i: math.dist((north[i], east[i], -alt[i]), path[i]))
        ax.add_patch(plt.Circle((path[k_min][1], path[k_min][0]), tr.radius_m, fill=False, color=f"C{k + 1}", lw=0.8))
        ax.plot([east[k_min], path[k_min][1]], [north[k_min], path[k_min][0]], ":", color="k", lw=0.8)
    if intruders:
        ax.legend(loc="best", fontsize=8)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.set_title("Plan view")
    written.append(_save(fig, out_dir / "plan_view.png", plt))

    deg = 180.0 / math.pi
    series = [
        ("thrust.png", "Thrust force", "thrust (N)", "thrust_n", "thrust_cmd_n", 1.0,
         [(airframe.thrust_max_n, "T max")]),
        ("bank.png", "Roll (bank) angle", "bank (deg)", "bank_rad", "bank_cmd_rad", deg,
         [(airframe.bank_max_rad * deg, "limit"), (airframe.bank_min_rad * deg, None)]),
        ("gamma.png", "Flight-path angle (the paper's angle of attack)", "gamma (deg)", "gamma_rad", "gamma_cmd_rad",
         deg, [(airframe.gamma_max_rad * deg, "limit"), (airframe.gamma_min_rad * deg, None)]),
        ("speed.png", "Speed", "airspeed (m/s)", "speed_mps", "speed_cmd_mps", 1.0,
         [(airframe.speed_min_mps, "V min"), (airframe.stall_speed_mps, "stall, eq. (8)")]),
        ("heading.png", "Heading (yaw) angle", "heading (deg)", "heading_rad", "heading_cmd_rad", deg, []),
    ]  # fmt: skip
    for fname, name, ylabel, column, cmd_column, scale, lines in series:
        fig, ax = plt.subplots(figsize=(7, 3.5))
        ax.plot(t, [v * scale for v in col(column)], lw=1.4, label="flown")
        ax.plot(t, [v * scale for v in col(cmd_column)], lw=0.9, ls="--", label="commanded")
        for extra_name, pts in (overlays or {}).items():
            if extra_name == cmd_column and pts:
                ax.plot([p[0] for p in pts], [p[1] * scale for p in pts], lw=0.9, ls=":", label="logged command")
        for value, label in lines:
            ax.axhline(value, color="r", lw=0.8, ls="-." if label != "V min" else "-", label=label)
        ax.set_xlabel("time (s)")
        ax.set_ylabel(ylabel)
        ax.set_title(name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
        written.append(_save(fig, out_dir / fname, plt))
    return written


def _plan_obstacles(ax, obstacles: Sequence[Obstacle], plt) -> None:  # type: ignore[no-untyped-def]
    """Obstacles on a plan view (east right, north up): keep-in walls dashed, the rest filled grey."""
    for ob in obstacles:
        if ob.shape == "keep-in":
            on, oe = _outline(ob)
            ax.plot(oe, on, "r--", lw=0.8)
        elif ob.vertices:
            ax.add_patch(plt.Polygon([(v[1], v[0]) for v in ob.vertices], color="grey", alpha=0.5))
        else:
            ax.add_patch(plt.Circle((ob.east_m, ob.north_m), ob.radius_m, color="grey", alpha=0.5))


def plot_fleet(rows: dict[str, Sequence[Row]], missions: dict[str, Mission], out_dir: Path, *,
               obstacles: Sequence[Obstacle] = (), intruders: Sequence[Track] = (), separation_m: float = 15.0,
               closest: dict | None = None, title: str = "") -> list[Path]:  # type: ignore[type-arg]  # fmt: skip
    """A fleet's figures: ``plan_view.png`` with every vehicle's and intruder's track (the closest pair joined,
    the protected radius drawn about it) and ``separation.png``, each vehicle's distance to its nearest other
    aircraft over time against the protected radius."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 6.5))
    _plan_obstacles(ax, obstacles, plt)
    t_all = sorted({round(r.t_s, 3) for rs in rows.values() for r in rs})
    for k, (name, rs) in enumerate(rows.items()):
        c = f"C{k % 10}"
        ax.plot([r.east_m for r in rs], [r.north_m for r in rs], color=c, lw=1.3, label=name)
        ax.plot([rs[0].east_m], [rs[0].north_m], "^", color=c)
        wps = missions[name].waypoints_ned
        ax.plot([w[1] for w in wps], [w[0] for w in wps], "o", color=c, ms=4, mfc="none")
    for tr in intruders:
        path = [tr.at(t) for t in t_all]
        ax.plot([q[1] for q in path], [q[0] for q in path], "k--", lw=1.0, label=f"intruder {tr.ident}")
    if closest is not None:
        a = closest.get("a_at", closest.get("vehicle_at"))
        b = closest.get("b_at", closest.get("intruder_at"))
        ax.plot([a[1], b[1]], [a[0], b[0]], "k:", lw=1.0)
        ax.add_patch(plt.Circle((a[1], a[0]), separation_m, fill=False, color="r", lw=0.8))
        ax.annotate(f"{closest['min_separation_m']:.1f} m at {closest['time_s']:.1f} s", (a[1], a[0]),
                    textcoords="offset points", xytext=(8, -12), fontsize=8)  # fmt: skip
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or "Fleet plan view")
    written = [_save(fig, out_dir / "plan_view.png", plt)]

    fig, ax = plt.subplots(figsize=(7, 3.5))
    at = {name: {round(r.t_s, 3): (r.north_m, r.east_m, -r.alt_m) for r in rs} for name, rs in rows.items()}
    for k, name in enumerate(rows):
        ts, ds = [], []
        for t, p in at[name].items():
            others = [q[t] for o, q in at.items() if o != name and t in q] + [tr.at(t) for tr in intruders]
            if others:
                ts.append(t)
                ds.append(min(math.dist(p, q) for q in others))
        ax.plot(ts, ds, color=f"C{k % 10}", lw=1.2, label=name)
    ax.axhline(separation_m, color="r", lw=0.8, label="protected radius")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("nearest other aircraft (m)")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title("Separation")
    written.append(_save(fig, out_dir / "separation.png", plt))
    return written


MIN_HEIGHT_SHARE = 0.2  # the 3D box's height, at least this share of its larger horizontal side


Box = tuple[float, float, float]


def box_aspect(north: Sequence[float], east: Sequence[float], alt: Sequence[float]) -> tuple[Box, float]:
    """The 3D view's box (north, east, altitude extents) at one scale on every axis, and the vertical
    exaggeration applied where the flight's height range is under ``MIN_HEIGHT_SHARE`` of its plan (a round
    number, stated on the axis): 20 m of height against 200 m of plan drawn at one scale is a flat sheet, and
    drawn at matplotlib's default cube a 15 m dome looked like a spike."""
    def extent(v: Sequence[float]) -> float:
        return max(max(v) - min(v), 1.0)

    n, e, h = extent(north), extent(east), extent(alt)
    side = max(n, e)
    exaggeration = 1.0
    if h < MIN_HEIGHT_SHARE * side:
        raw = MIN_HEIGHT_SHARE * side / h
        exaggeration = next((k for k in (2.0, 5.0, 10.0, 20.0, 50.0) if k >= raw), 100.0)
    return (n, e, h * exaggeration), exaggeration


def _save(fig, path: Path, plt) -> Path:  # type: ignore[no-untyped-def]
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
