"""Paper-style figures of a run (matplotlib, Agg backend, no display needed)."""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np


def _plt():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _col(rows: Sequence[dict], key: str) -> np.ndarray:
    return np.array([r.get(key, math.nan) if r.get(key) is not None else math.nan
                     for r in rows], float)


def plot_run(rows: Sequence[dict], path: str, title: str = '') -> None:
    """e_cx, e_tx, h13, h33 with their desired trajectories, v, w, delta and the path."""
    plt = _plt()
    t = _col(rows, 't')
    fig, ax = plt.subplots(3, 3, figsize=(13, 10))
    panels = [('e_cx', 'e_cx_d', 'e_cx (px)'), ('e_tx', 'e_tx_d', 'e_tx (px)'),
              ('h13', 'h13_d', 'h13 (px)'), ('h33', 'h33_d', 'h33')]
    for a, (k, kd, lab) in zip(ax.flat[:4], panels):
        a.plot(t, _col(rows, k), 'b-', lw=1, label='measured')
        a.plot(t, _col(rows, kd), 'r--', lw=1, label='desired')
        a.set_ylabel(lab)
        a.set_xlabel('t (s)')
        y = _col(rows, k)
        finite = y[np.isfinite(y)]
        if finite.size:  # the epipoles blow up at short baseline: clip to the bulk
            lo, hi = np.percentile(finite, [2, 98])
            pad = 0.2 * (hi - lo + 1e-9)
            a.set_ylim(lo - pad, hi + pad)
    ax.flat[0].legend(fontsize=8)
    ax.flat[4].plot(t, _col(rows, 'v'))
    ax.flat[4].set_ylabel('v (m/s)')
    ax.flat[5].plot(t, _col(rows, 'w'))
    ax.flat[5].set_ylabel('w (rad/s)')
    ax.flat[6].step(t, _col(rows, 'delta'), where='post')
    ax.flat[6].set_ylabel('delta (1 epipolar, 0 homography)')
    ax.flat[6].set_ylim(-1.2, 1.2)
    for a in ax.flat[4:7]:
        a.set_xlabel('t (s)')
    pa = ax.flat[7]
    pa.plot(_col(rows, 'x'), _col(rows, 'z'), 'k-')
    pa.plot([0], [0], 'r*', ms=12)
    pa.set_xlabel('x (m)')
    pa.set_ylabel('z (m)')
    pa.set_aspect('equal', adjustable='datalim')
    pa.set_title('path (paper frame)')
    ax.flat[8].plot(t, _col(rows, 'f_inliers'), label='F inliers')
    ax.flat[8].plot(t, _col(rows, 'h_inliers'), label='H inliers')
    ax.flat[8].legend(fontsize=8)
    ax.flat[8].set_xlabel('t (s)')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_overlay(runs: Sequence[tuple[str, Sequence[dict]]], path: str, keys: Sequence[str],
                 title: str = '') -> None:
    """Several runs superposed (Figs. 3, 5, 8): one panel per key plus the paths."""
    plt = _plt()
    n = len(keys) + 1
    fig, ax = plt.subplots(1, n, figsize=(4 * n, 4))
    styles = ['-', '--', ':', '-.']
    for i, (label, rows) in enumerate(runs):
        t = _col(rows, 't')
        for a, k in zip(ax[:-1], keys):
            a.plot(t, _col(rows, k), 'k' + styles[i % 4], lw=1, label=label)
            a.set_title(k)
            a.set_xlabel('t (s)')
        ax[-1].plot(_col(rows, 'x'), _col(rows, 'z'), 'k' + styles[i % 4], label=label)
    ax[-1].plot([0], [0], 'r*', ms=12)
    ax[-1].set_xlabel('x (m)')
    ax[-1].set_ylabel('z (m)')
    ax[-1].legend(fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_sweep(xs: Sequence[float], errs: Sequence[dict], path: str, xlabel: str,
               title: str = '') -> None:
    """Final error in x, z, phi against a swept parameter (Fig. 10)."""
    plt = _plt()
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.5))
    for a, k, lab in zip(ax, ('x_m', 'z_m', 'phi_deg'), ('|x| (m)', '|z| (m)', '|phi| (deg)')):
        a.plot(xs, [e[k] for e in errs], 'ko-')
        a.set_xlabel(xlabel)
        a.set_ylabel(lab)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
