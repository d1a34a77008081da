"""Rendering of the relay environment's frames (kept out of the dynamics).

Two panels: a top view (terrain hillshade with elevation tint, the flight area, no-fly boxes,
base and target stations, UAV trails and current positions, and every hop of the chain drawn as a
line coloured by its worst directional margin: red below 0 dB, green above) and a side view of
each UAV's altitude and the real-terrain height under it over time.

* ``rgb_array``: matplotlib's Agg canvas through an explicit :class:`matplotlib.figure.Figure`
  (no pyplot state), returned as an ``(H, W, 3)`` uint8 array.
* ``human``: the same figure in a pyplot window, refreshed with ``plt.pause``. It needs a display
  and an interactive matplotlib backend; without one (a headless machine, the Agg backend) the
  call warns once and does nothing (``render()`` returns None either way, as PettingZoo asks).
  Use ``rgb_array`` and write frames to a video or PNG there.

The static artists (terrain, boxes, stations) are drawn once per scenario; each call only moves
the trails, markers and hop lines (a frame is one Agg redraw).
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any, Mapping

import numpy as np

__all__ = ["RelayRenderer", "display_available"]

_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def display_available() -> bool:
    """Whether a ``human`` window can be shown: an interactive matplotlib backend and, on Linux,
    an X11 or Wayland display."""
    import matplotlib

    backend = str(matplotlib.get_backend()).lower()
    if backend in _NON_INTERACTIVE:
        return False
    if backend.startswith("module://matplotlib_inline"):
        return True
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    return True


class RelayRenderer:
    """Draws an environment's current episode; keeps its figure between calls."""

    def __init__(self, mode: str, *, figsize: tuple[float, float] = (9.0, 5.0), dpi: int = 80) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"render mode must be 'rgb_array' or 'human', got {mode!r}")
        self.mode = mode
        self.figsize = figsize
        self.dpi = dpi
        self._fig = None
        self._canvas = None
        self._scenario = None
        self._n_steps = None
        self._background = None
        self._dynamic: list[Any] = []
        self._warned = False
        self._plt = None

    # ------------------------------------------------------------------ public
    def render(self, data: Mapping[str, Any], fps: float = 10.0) -> np.ndarray | None:
        """Draw one frame of ``data`` (the environment's ``render_data``: scenario, positions so far,
        hop margins, ...); ``fps`` paces the ``human`` window. Returns ``(H, W, 3)`` uint8 for
        ``rgb_array``, else None."""
        if self.mode == "disabled":
            return None
        if self.mode == "human" and self._plt is None:
            if not display_available():
                if not self._warned:
                    warnings.warn(
                        "render_mode='human' needs a display and an interactive matplotlib backend; none is "
                        "available, so nothing is shown. Use render_mode='rgb_array' on headless machines.",
                        stacklevel=3,
                    )
                    self._warned = True
                return None
        if self._fig is None or data["scenario"] is not self._scenario or data["n_steps"] != self._n_steps:
            try:
                self._build(data)
            except Exception as exc:  # a broken GUI backend: degrade to a no-op, as without a display
                if self.mode != "human":
                    raise
                warnings.warn(f"render_mode='human': cannot open a matplotlib window ({exc}); nothing is shown.",
                              stacklevel=3)
                self._fig, self._plt, self._warned = None, None, True
                self.mode = "disabled"
                return None
        self._update(data)
        if self.mode == "rgb_array":
            # Blit: the static background was rendered once; redraw only the moving artists.
            self._canvas.restore_region(self._background)
            for artist in self._dynamic:
                self._fig.draw_artist(artist)
            return np.asarray(self._canvas.buffer_rgba())[..., :3].copy()
        self._fig.canvas.draw_idle()
        self._plt.pause(1.0 / float(fps))
        return None

    def close(self) -> None:
        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        self._fig = None
        self._canvas = None
        self._scenario = None

    # ------------------------------------------------------------------ drawing
    def _new_figure(self):
        if self.mode == "human":
            import matplotlib.pyplot as plt

            self._plt = plt
            plt.ion()
            fig = plt.figure(figsize=self.figsize, dpi=self.dpi)
            return fig, fig.canvas
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=self.figsize, dpi=self.dpi)
        return fig, FigureCanvasAgg(fig)

    def _build(self, data: dict[str, Any]) -> None:
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Rectangle

        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        fig, canvas = self._new_figure()
        self._fig, self._canvas = fig, canvas
        sc, w = data["scenario"], data["arrays"]
        self._scenario = sc
        terrain = w.terrain
        gs = fig.add_gridspec(1, 2, width_ratios=(1.5, 1.0), wspace=0.25, left=0.06, right=0.98, top=0.92, bottom=0.1)
        ax = fig.add_subplot(gs[0, 0])
        side = fig.add_subplot(gs[0, 1])
        self._ax, self._side = ax, side

        x_km, y_km = terrain.x_m / 1e3, terrain.y_m / 1e3
        extent = (x_km[0], x_km[-1], y_km[0], y_km[-1])
        ax.imshow(terrain.hillshade(), origin="lower", extent=extent, cmap="gray", zorder=0)
        ax.imshow(terrain.elevation_m, origin="lower", extent=extent, cmap="terrain", alpha=0.35, zorder=1)
        lo, hi = w.area_lo / 1e3, w.area_hi / 1e3
        ax.add_patch(Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False, ec="k", ls="--", lw=1.0, zorder=2))
        for b in w.no_fly:
            ax.add_patch(Rectangle((b[0] / 1e3, b[2] / 1e3), (b[1] - b[0]) / 1e3, (b[3] - b[2]) / 1e3,
                                   fc="k", alpha=0.4, ec="k", zorder=2))
        st = w.stations / 1e3
        ax.scatter(st[:, 0], st[:, 1], marker="D", s=50, c="k", zorder=6)
        ax.annotate("base", st[0, :2], xytext=(4, 4), textcoords="offset points", fontsize=7)
        ax.annotate("target", st[1, :2], xytext=(4, 4), textcoords="offset points", fontsize=7)
        ax.set_xlim(extent[0], extent[1])
        ax.set_ylim(extent[2], extent[3])
        ax.set_aspect("equal")
        ax.set_xlabel("east [km]", fontsize=8)
        ax.set_ylabel("north [km]", fontsize=8)
        ax.tick_params(labelsize=7)

        n = w.n_uavs
        colors = [f"C{k % 10}" for k in range(n)]
        self._hops = LineCollection([], linewidths=2.0, cmap="RdYlGn", zorder=4)
        self._hops.set_clim(-20.0, 20.0)
        ax.add_collection(self._hops)
        self._trails = [ax.plot([], [], "-", color=c, lw=1.0, zorder=5)[0] for c in colors]
        self._marks = ax.scatter(np.zeros(n), np.zeros(n), c=colors, s=30, edgecolors="k", zorder=7)
        ax.scatter(w.starts[:, 0] / 1e3, w.starts[:, 1] / 1e3, marker="D", s=20, c="tab:red", zorder=6)
        fig.colorbar(self._hops, ax=ax, shrink=0.7, label="hop margin [dB]")
        self._title = fig.suptitle("", fontsize=9)

        t_end = data["n_steps"] * w.dt_s
        side.set_xlim(0.0, t_end)
        z_lo = min(float(w.area_lo[2]), float(terrain.elevation_m.min()))
        side.set_ylim(z_lo, float(w.area_hi[2]) * 1.05 + 1.0)
        side.axhline(w.area_hi[2], color="r", lw=0.8, ls="--")
        side.set_xlabel("time [s]", fontsize=8)
        side.set_ylabel("altitude [m]", fontsize=8)
        side.tick_params(labelsize=7)
        self._alt = [side.plot([], [], "-", color=c, lw=1.2, label=a)[0] for c, a in zip(colors, data["agents"])]
        self._ground = [side.plot([], [], ":", color=c, lw=0.9)[0] for c in colors]
        side.legend(fontsize=6, loc="lower right")
        self._n_steps = data["n_steps"]
        self._dynamic = [self._hops, *self._trails, self._marks, self._title, *self._alt, *self._ground]
        if self.mode == "rgb_array":
            for artist in self._dynamic:
                artist.set_animated(True)  # left out of the background render
            canvas.draw()
            self._background = canvas.copy_from_bbox(fig.bbox)

    def _update(self, data: dict[str, Any]) -> None:
        w = data["arrays"]
        p = data["positions_m"]  # (t+1, n, 3)
        t = data["step"]
        cur = p[-1]
        nodes = w.nodes(cur) / 1e3
        segs = np.stack((nodes[:-1, :2], nodes[1:, :2]), axis=1)
        m = data["margin_db"][-1].reshape(-1, 2).min(axis=1)  # worst direction of each hop
        self._hops.set_segments(list(segs))
        self._hops.set_array(np.clip(m, -40.0, 40.0))
        for k, line in enumerate(self._trails):
            line.set_data(p[:, k, 0] / 1e3, p[:, k, 1] / 1e3)
        self._marks.set_offsets(cur[:, :2] / 1e3)
        times = np.arange(t + 1) * w.dt_s
        ground = p[:, :, 2] - data["clearance_m"]
        for k in range(w.n_uavs):
            self._alt[k].set_data(times, p[:, k, 2])
            self._ground[k].set_data(times, ground[:, k])
        up = bool(data["chain_up"][-1])
        self._title.set_text(
            f"{data['scenario'].name}  step {t}/{data['n_steps']}  t = {t * w.dt_s:.0f} s  "
            f"chain ({data['link_mode']}): {'UP' if up else 'down'}"
        )
