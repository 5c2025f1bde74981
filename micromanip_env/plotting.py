"""Figures of the hand model (matplotlib, imported lazily; ``pip install 'microhand[plot]'``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .extras import missing_extra_message
from .hand import HandModel

__all__ = ["draw_object", "grasp_map_figure", "pyplot", "save_figure"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend, or an ImportError naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the install
        raise ImportError(f"figures {missing_extra_message('matplotlib')}") from None
    return plt


def save_figure(fig, path: str | Path, dpi: float = 130) -> Path:
    """Lay out ``fig``, write it to ``path`` (creating its folders) at ``dpi`` and close it.

    :returns: ``path`` as a :class:`~pathlib.Path`.
    """
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path


def vertex_arc_lengths(model: HandModel) -> np.ndarray:
    """Arc length of each vertex along the contour, µm."""
    return np.concatenate([[0.0], np.cumsum(model.obj.edge_lengths)[:-1]])


def draw_object(ax, model: HandModel, *, normals: bool = True) -> None:
    """The object with its samples (admissible ones filled) and outward normals."""
    verts = np.vstack([model.obj.vertices, model.obj.vertices[:1]])
    ax.fill(verts[:, 0], verts[:, 1], color="0.85", edgecolor="0.2", lw=1.2)
    smp = model.samples
    adm = model.tables.admissible
    ax.scatter(*smp.points[adm].T, s=10, color="tab:blue", zorder=3, label="admissible sample")
    ax.scatter(*smp.points[~adm].T, s=10, facecolor="none", edgecolor="tab:red", zorder=3,
               label="not admissible")
    if normals:
        scale = 0.6 * model.params.finger_radius
        ax.quiver(smp.points[:, 0], smp.points[:, 1], smp.normals[:, 0], smp.normals[:, 1],
                  angles="xy", scale_units="xy", scale=1 / scale, width=0.003, color="0.4")
    for i, (x, y) in enumerate(model.obj.vertices):
        ax.annotate(f"v{i}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax.set_aspect("equal")
    ax.set_xlabel("x (µm, object frame)")
    ax.set_ylabel("y (µm)")


def grasp_map_figure(model: HandModel, out: str | Path) -> Path:
    """Stable 2-finger grasps as a map over the two contact positions (arc lengths), with the
    object's vertices marked on both axes, beside the object with its samples and normals."""
    plt = pyplot()
    t = model.tables
    smp = model.samples
    length = model.obj.perimeter
    fig, (ax_map, ax_obj) = plt.subplots(1, 2, figsize=(12, 5.6), gridspec_kw={"width_ratios": [1.1, 1]})
    quality = np.where(t.stable2, t.quality2, np.nan)
    extent = (0, length, 0, length)
    ax_map.imshow(np.isfinite(t.quality2), origin="lower", extent=extent, cmap="Greys", vmin=0,
                  vmax=4, interpolation="nearest")
    im = ax_map.imshow(quality, origin="lower", extent=extent, cmap="viridis",
                       interpolation="nearest")
    fig.colorbar(im, ax=ax_map, label="ε-quality of stable grasps (µN)", shrink=0.8)
    ticks = vertex_arc_lengths(model)
    for s_v in ticks:
        ax_map.axvline(s_v, color="tab:red", lw=0.6, alpha=0.7)
        ax_map.axhline(s_v, color="tab:red", lw=0.6, alpha=0.7)
    labels = [f"v{i}" for i in range(len(ticks))]
    ax_map.set_xticks(ticks, labels)
    ax_map.set_yticks(ticks, labels)
    ax_map.set_xlabel("contact 1: arc length s₁ (vertices marked)")
    ax_map.set_ylabel("contact 2: arc length s₂")
    counts = t.counts()
    ax_map.set_title(
        f"stable 2-finger grasps of '{model.obj.name}' (l={model.n_samples}, ds={smp.ds:.1f} µm): "
        f"{counts['stable2']} of {counts['admissible2']} admissible", fontsize=9,
    )
    draw_object(ax_obj, model)
    ax_obj.legend(loc="upper right", fontsize=8)
    ax_obj.set_title(f"'{model.obj.name}': samples and outward normals", fontsize=9)
    return save_figure(fig, out, dpi=130)
