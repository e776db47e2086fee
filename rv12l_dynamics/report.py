"""Seam reports: the paper's figures 4-7 (joint positions and drive torques over time) for any replayed seam.

From a replay's series (replay.ReplaySeries): joint positions (deg) and drive torques
(N m) over time with the jump detector's events marked and labelled, the eq. 2 torque
breakdown (inertial, Coriolis + centrifugal, gravity, external) per joint, and a table of
the events; written as PNG files (matplotlib, Agg backend), one self-contained HTML page
(the images embedded as base64) and CSV files of the series and events. Times are seconds
from the first input message of the bag.
"""

from __future__ import annotations

import base64
import csv
import html
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rv12l_dynamics.errors import Rv12lError
from rv12l_dynamics.engine.messages import TORQUE_TERMS
from rv12l_dynamics.bags.outputs import REPORT_MARKER, Target, claim, report_kind, staged

if TYPE_CHECKING:
    from rv12l_dynamics.bags.replay import ReplaySeries, ReplaySummary

TERM_LABELS = {'inertial': 'inertial A(q) qdd', 'coriolis_centrifugal': 'Coriolis + centrifugal',
               'gravity': 'gravity D(q)', 'external': 'external (tool wrench)'}
CLUSTER_S = 0.05
"""Events closer than this (s) are marked as one group: a jump fires several checks at once."""
FILES = ('positions.png', 'torques.png', 'torque_terms.png', 'report.html', 'series.csv', 'events.csv')
OPTIONAL_FILES = ('residual.png',)
"""Written when the replay has them (the torque residual: joint_states with efforts)."""


class ReportError(Rv12lError):
    """A report that cannot be drawn: there is nothing to plot."""


REPORT = report_kind(FILES + OPTIONAL_FILES)
"""A report folder: FILES and the marker; --force replaces nothing else (outputs.claim)."""


def check_report_dir(path: str | Path, force: bool = False, inputs=(), others=()) -> Target:
    """Claim a report folder (outputs.claim; checked before a long replay): a folder holding
    files is taken only with force and only if it is a report this package wrote."""
    return claim(path, REPORT, force, inputs=inputs, others=others)


def event_groups(events, t0_s: float, cluster_s: float = CLUSTER_S) -> list[dict]:
    """Events in time order, grouped when within cluster_s of the group's first: for marking.

    Each group: t_s (from t0), level (1 WARN, 2 ERROR), label (kinds with joints), events.
    """
    groups: list[dict] = []
    for e in sorted(events, key=lambda e: (e.t_s, e.index)):
        t = e.t_s - t0_s
        if groups and t - groups[-1]['t_s'] <= cluster_s:
            g = groups[-1]
        else:
            g = {'t_s': t, 'events': [], 'level': 0}
            groups.append(g)
        g['events'].append(e)
        g['level'] = max(g['level'], int(e.severity))
    for g in groups:
        kinds: dict[str, list[str]] = {}
        for e in g['events']:
            joints = kinds.setdefault(e.kind.value, [])
            j = (e.joint or 'arm').replace('joint_', 'j')
            if j not in joints:
                joints.append(j)
        g['label'] = f't={g["t_s"]:.3f} s: ' + '; '.join(f'{k} {",".join(v)}' for k, v in kinds.items())
    return groups


LABEL_PT = 7.0
"""Width of one character of an event label (fontsize 9, bold), points: for laying them out."""


def label_rows(x_pt: list[float], widths_pt: list[float], gap_pt: float = 3.0) -> list[int]:
    """Row (0 = top) for labels at x_pt (points, in time order) of widths_pt: each goes into
    the first row whose last label ends before it starts, so that no two overprint."""
    ends: list[float] = []
    rows = []
    for x, w in zip(x_pt, widths_pt):
        row = next((r for r, end in enumerate(ends) if end + gap_pt <= x), len(ends))
        if row == len(ends):
            ends.append(x + w)
        else:
            ends[row] = x + w
        rows.append(row)
    return rows


def _shade(ax, spans) -> None:
    """Shade the seams of a program (the air moves between them stay white)."""
    for a, b in spans:
        ax.axvspan(a, b, color='#f3e6c8', alpha=0.6, lw=0, zorder=-1)


def _mark(ax, groups, label: bool) -> None:
    for g in groups:
        color = '#c0392b' if g['level'] >= 2 else '#e67e22'
        ax.axvline(g['t_s'], color=color, lw=1.2, ls='--', alpha=0.8, zorder=0)
    if not label or not groups:
        return
    ax.figure.canvas.draw()  # the axes' final size, for the label layout in points
    box = ax.get_window_extent()
    scale = 72.0 / ax.figure.dpi
    lo, hi = ax.get_xlim()
    x_pt = [(g['t_s'] - lo) / (hi - lo) * box.width * scale for g in groups]
    texts = [f'E{n + 1}' for n in range(len(groups))]
    rows = label_rows(x_pt, [LABEL_PT * len(t) + 4 for t in texts])
    for g, text, row in zip(groups, texts, rows):
        color = '#c0392b' if g['level'] >= 2 else '#e67e22'
        ax.annotate(text, xy=(g['t_s'], 1.0), xycoords=('data', 'axes fraction'), xytext=(2, -12 - 12 * row),
                    textcoords='offset points', color=color, fontsize=9, fontweight='bold',
                    bbox={'boxstyle': 'square,pad=0.1', 'fc': 'white', 'ec': 'none', 'alpha': 0.85})


DARK_RED = '#7b241c'  # the effort limits and what is off scale or beyond them


def robust_range(values: np.ndarray, limit: float | None, share: float = 0.005) -> tuple[float, float]:
    """y range (N m) that shows a seam's torques when a few cycles spike far beyond them:
    the values between the share and 1 - share quantiles, with 0, padded 10 %; never wider
    than 1.1 x the effort limit (N m) when known."""
    v = values[np.isfinite(values)]
    if not v.size:
        return -1.0, 1.0
    lo, hi = (float(x) for x in np.quantile(v, [share, 1.0 - share]))
    lo, hi = min(lo, 0.0), max(hi, 0.0)
    pad = max(0.1 * (hi - lo), 0.5)
    lo, hi = lo - pad, hi + pad
    if limit is not None and np.isfinite(limit) and limit > 0:
        lo, hi = max(lo, -1.1 * limit), min(hi, 1.1 * limit)
    return lo, hi


def effort_limit_marks(limit_nm: float, lo: float, hi: float) -> tuple[list[float], str | None]:
    """The effort limit lines (N m) that fall inside the y range (lo, hi), and the panel's note
    when one is off it (the seam's torques far inside the limits): the caption's "dash-dot: the
    effort limits" holds for every panel."""
    shown = [y for y in (-limit_nm, limit_nm) if lo < y < hi]
    return shown, None if len(shown) == 2 else f'effort limit \u00b1{limit_nm:.0f} N m, off scale'


def _mark_beyond(ax, t, lines, lo: float, hi: float) -> None:
    """Values beyond the y range as triangles at its edge, and how far they went."""
    worst, n = 0.0, 0
    for values, color in lines:
        for side, edge, marker in ((values > hi, hi, '^'), (values < lo, lo, 'v')):
            if side.any():
                ax.plot(t[side], np.full(int(side.sum()), edge), marker, color=color, ms=5, clip_on=False,
                        zorder=4)
                n += int(side.sum())
                worst = max(worst, float(np.max(np.abs(values[side]))))
    if n:
        ax.set_title(f'{n} values off scale (up to {worst:.3g} N m)', loc='right', fontsize=8, color=DARK_RED,
                     pad=2)


def _mark_nonfinite(ax, t, values) -> None:
    """Non-finite samples (which a line plot leaves out unseen) as red crosses along the top."""
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    ax.plot(t[bad], np.ones(int(bad.sum())), 'x', color='#c0392b', ms=9, mew=2, clip_on=False,
            transform=ax.get_xaxis_transform(), zorder=5)
    ax.text(0.99, 0.97, f'NON-FINITE x{int(bad.sum())}', transform=ax.transAxes, ha='right', va='top',
            color='#c0392b', fontsize=9, fontweight='bold')


def _legend_events(fig, groups) -> None:
    if not groups:
        fig.text(0.01, 0.005, 'jump detector: no events', fontsize=9, color='#27ae60')
        return
    shown = groups[:6]
    text = '\n'.join(f'E{n + 1} {g["label"]}' for n, g in enumerate(shown))
    if len(groups) > len(shown):
        text += f'\n... {len(groups) - len(shown)} more event groups (see the events table)'
    fig.text(0.01, 0.005, text, fontsize=8, va='bottom', family='monospace', color=DARK_RED)


def figures(series: ReplaySeries, title: str, out: Path, spans=()) -> dict[str, Path]:
    """The three PNG figures in `out`; returns name -> path. spans: (start, end) s on the
    figures' time axis of the seams of a program, shaded."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = series.t_s - series.t0_s
    names = series.joint_names
    groups = event_groups(series.events, series.t0_s)
    n_lines = min(len(groups), 6) + (1 if len(groups) > 6 else 0) if groups else 1
    bottom = 0.06 + 0.022 * n_lines
    paths = {}

    # Figs. 4 and 6: the joint positions over the seam.
    fig, ax = plt.subplots(figsize=(11, 6.5))
    for j, name in enumerate(names):
        ax.plot(t, np.degrees(series.q_rad[:, j]), lw=1.4, label=name)
    _mark(ax, groups, label=True)
    _shade(ax, spans)
    ax.set_xlabel('time since the first input, s' + (' (seams shaded)' if spans else ''))
    ax.set_ylabel('joint position, deg')
    ax.set_title(f'{title}: joint positions')
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', bbox_to_anchor=(1.0, 1.0), title='joint')
    fig.subplots_adjust(left=0.08, right=0.86, top=0.93, bottom=bottom + 0.06)
    _legend_events(fig, groups)
    paths['positions.png'] = out / 'positions.png'
    fig.savefig(paths['positions.png'], dpi=110)
    plt.close(fig)
    if series.residual is not None:
        paths['residual.png'] = _residual_figure(plt, series, title, out / 'residual.png')

    # Figs. 5 and 7: the drive torques, one panel per joint (their scales differ 100-fold).
    rows = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.3 * rows + 1.4), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j // 2][j % 2]
        ax.plot(t, series.tau_nm[:, j], lw=1.2, color=f'C{j}')
        _mark(ax, groups, label=(j < 2))
        _shade(ax, spans)
        _mark_nonfinite(ax, t, series.tau_nm[:, j])
        ax.set_ylabel(f'{name}, N m')
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time since the first input, s')
    for k in range(len(names), rows * 2):
        axes[k // 2][k % 2].set_visible(False)
    fig.suptitle(f'{title}: drive torques (commanded, after clamping)')
    fig.subplots_adjust(left=0.08, right=0.98, top=0.92, bottom=bottom + 0.05, hspace=0.25, wspace=0.22)
    _legend_events(fig, groups)
    paths['torques.png'] = out / 'torques.png'
    fig.savefig(paths['torques.png'], dpi=110)
    plt.close(fig)

    # Eq. 2 breakdown: M = A(q) qdd + [Coriolis + centrifugal] + D(q) (+ the tool wrench).
    # A jump's terms reach ~1e6 N m for a cycle or two: the axes show the seam (robust_range)
    # and mark what is off scale.
    limits = series.effort_limit_nm
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.3 * rows + 1.4), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j // 2][j % 2]
        lines = []
        for k, term in enumerate(TORQUE_TERMS):
            ax.plot(t, series.terms_nm[term][:, j], lw=1.0, label=TERM_LABELS[term], color=f'C{k}')
            lines.append((series.terms_nm[term][:, j], f'C{k}'))
        total = sum(series.terms_nm[term][:, j] for term in TORQUE_TERMS)
        ax.plot(t, total, lw=1.0, color='k', ls=':', label='sum (before clamping)')
        lines.append((total, 'k'))
        lo, hi = robust_range(np.concatenate([v for v, _ in lines]), None if limits is None else float(limits[j]))
        ax.set_ylim(lo, hi)
        _mark_beyond(ax, t, lines, lo, hi)
        if limits is not None:
            shown, note = effort_limit_marks(float(limits[j]), lo, hi)
            for y in shown:
                ax.axhline(y, color=DARK_RED, lw=0.8, ls='-.', alpha=0.6, label='effort limit')
            if note:
                ax.text(0.99, 0.03, note, transform=ax.transAxes, ha='right', va='bottom', fontsize=7, color=DARK_RED)
        _mark(ax, groups, label=(j < 2))
        _shade(ax, spans)
        ax.set_ylabel(f'{name}, N m')
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time since the first input, s')
    for k in range(len(names), rows * 2):
        axes[k // 2][k % 2].set_visible(False)
    legend = {}  # one entry per label over all panels: the limit line may be in any of them
    for ax in axes.flat:
        for handle, label in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(label, handle)
    fig.suptitle(f'{title}: torque breakdown (eq. 2), N m', y=0.99)
    fig.legend(list(legend.values()), list(legend), loc='upper center', bbox_to_anchor=(0.5, 0.955), ncol=6,
               fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.89, bottom=0.08, hspace=0.25, wspace=0.22)
    paths['torque_terms.png'] = out / 'torque_terms.png'
    fig.savefig(paths['torque_terms.png'], dpi=110)
    plt.close(fig)
    return paths


def _residual_figure(plt, series: ReplaySeries, title: str, path: Path) -> Path:
    """The torque residual of each joint against its contact threshold, contacts marked."""
    t, r, thr, names, contacts = series.residual
    t = t - series.t0_s
    rows = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(12, 2.1 * rows + 1.4), sharex=True, squeeze=False)
    for j, name in enumerate(names):
        ax = axes[j // 2][j % 2]
        ax.plot(t, r[:, j], lw=1.0, color='#1f77b4')
        for sign in (1, -1):
            ax.axhline(sign * thr[j], color='#d62728', lw=0.9, ls='--')
        for c in contacts:
            ax.axvspan(c.onset_s - series.t0_s, (c.ended_s if c.ended_s is not None else t[-1] + series.t0_s)
                       - series.t0_s, color='#d62728', alpha=0.15, lw=0)
        ax.set_ylabel(f'{name}, N m')
        ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('time since the first input, s')
    if len(names) % 2:
        axes[-1][-1].set_visible(False)
    fig.suptitle(f'{title}: torque residual (momentum observer) against the contact thresholds (dashed); '
                 f'{len(contacts)} contact(s) shaded', fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_series_csv(series: ReplaySeries, path: Path) -> None:
    """One row per published cycle: time (s), source, q (rad), qd (rad/s), tau and eq. 2 terms (N m)."""
    names = series.joint_names
    head = ['t_s', 'source'] + [f'q_rad.{j}' for j in names] + [f'qd_rad_s.{j}' for j in names] \
        + [f'tau_nm.{j}' for j in names] + [f'{term}_nm.{j}' for term in TORQUE_TERMS for j in names]
    t = series.t_s - series.t0_s
    cols = np.hstack([series.q_rad, series.qd_rad_s, series.tau_nm,
                      *[series.terms_nm[term] for term in TORQUE_TERMS]])
    with path.open('w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(head)
        for i in range(len(t)):
            w.writerow([f'{t[i]:.6f}', series.source[i], *(f'{v:.9g}' for v in cols[i])])


def event_rows(series: ReplaySeries) -> list[dict]:
    return [{'t_s': f'{e.t_s - series.t0_s:.6f}', 'kind': e.kind.value, 'joint': e.joint or '',
             'severity': e.severity.name, 'magnitude': f'{e.magnitude:.6g}', 'threshold': f'{e.threshold:.6g}',
             'unit': e.unit, 'cause': e.cause} for e in series.events]


def _html(summary: ReplaySummary, title: str, images: dict[str, Path], events: list[dict]) -> str:
    def img(name: str, alt: str) -> str:
        data = base64.b64encode(images[name].read_bytes()).decode('ascii')
        return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"><figcaption>{html.escape(alt)}</figcaption></figure>'

    residual_html = ''
    if 'residual.png' in images:
        n = len(summary.contacts)
        residual_html = (f"<h2>Torque residual (contact supervision)</h2><p>{n} contact(s)"
                         + (': ' + '; '.join(html.escape(f'at {c.detected_s - summary.t0_s:.3f} s on {", ".join(c.joints)}, '
                                                         f'{np.linalg.norm(c.wrench_base[:3]):.0f} N at the tool')
                                             for c in summary.contacts[:10]) if n else '')
                         + ".</p>" + img('residual.png', 'Torque residual per joint, N m, against the contact thresholds'))

    kinds = summary.jumps_by_kind
    rows = ''.join(
        '<tr>' + ''.join(f'<td>{html.escape(str(e[k]))}</td>' for k in
                         ('t_s', 'kind', 'joint', 'severity', 'magnitude', 'threshold', 'unit', 'cause')) + '</tr>'
        for e in events)
    nonfinite = summary.nonfinite_torques
    peaks = ''.join(f'<tr><td>{html.escape(j)}</td><td>{summary.peak_torque_nm.get(j, 0.0):.2f}'
                    + (f' <span class="bad">NON-FINITE x{nonfinite[j]}</span>' if j in nonfinite else '')
                    + f'</td><td>{summary.peak_time_s.get(j, 0.0):.3f}</td></tr>' for j in summary.joint_names)
    verdict = (f'<p class="bad">{len(summary.events)} jump-detector events: '
               + html.escape(', '.join(f'{k} {v}' for k, v in sorted(kinds.items()))) + '</p>') if kinds \
        else '<p class="good">No jumps: joint motion and torques are continuous.</p>'
    seam = _seam_html(summary)
    limits_caption = ('' if summary.series is None or summary.series.effort_limit_nm is None else
                      '; dash-dot: the effort limits, where the axes reach them (a panel they are off says '
                      'their value)')
    damaged = f'<p class="bad">Damaged bag: {html.escape(summary.damaged)}</p>' if summary.damaged else ''
    t0_ns = round(summary.t0_s * 1e9) if summary.cycles else None
    damaged += ''.join(f'<p class="bad">Gap: {html.escape(g.describe(t0_ns))}</p>' for g in summary.gaps)
    damaged += ''.join(f'<p class="bad">Warning: {html.escape(w)}</p>' for w in summary.warnings)
    return f'''<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 1250px; color: #222; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }}
td, th {{ border: 1px solid #bbb; padding: 0.25em 0.6em; text-align: left; vertical-align: top; }}
th {{ background: #eee; }} img {{ max-width: 100%; }} figure {{ margin: 1.5em 0; }}
.bad {{ color: #a93226; font-weight: bold; }} .good {{ color: #1e8449; font-weight: bold; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Bag <code>{html.escape(str(summary.bag))}</code>: {summary.cycles} control cycles over {summary.duration_s:.3f} s
of bag time, {summary.commands} effort commands; inputs {html.escape(', '.join(f'{k} {v}' for k, v in summary.inputs.items()))}.
Times are seconds since the first input message.</p>
{seam}{verdict}{damaged}
<h2>Joint positions (figs. 4 and 6)</h2>{img('positions.png', 'Joint positions over time, deg, with the jump events marked')}
<h2>Drive torques (figs. 5 and 7)</h2>{img('torques.png', 'Commanded drive torques over time, N m, with the jump events marked')}
<h2>Torque breakdown (eq. 2)</h2>{img('torque_terms.png', 'Inertial, Coriolis + centrifugal, gravity and external torque terms, N m; the axes show the seam, values off scale are triangles at the edge' + limits_caption)}{residual_html}
<h2>Peak torques</h2>
<table><tr><th>joint</th><th>peak |torque| (of the finite values), N m</th><th>at t, s</th></tr>{peaks}</table>
<h2>Events ({len(events)})</h2>
<table><tr><th>t, s</th><th>kind</th><th>joint</th><th>severity</th><th>magnitude</th><th>threshold</th><th>unit</th><th>cause</th></tr>{rows}</table>
</body></html>
'''


def _seam_html(summary: ReplaySummary) -> str:
    """The start configuration and branch, and for a bag `rv12l plan -o` wrote (or its replay)
    the planner's verdict and the advisor's recommendation."""
    series = summary.series
    q0 = ', '.join(f'{v:.2f}' for v in np.degrees(series.q_rad[0])) if series is not None and len(series.t_s) else '?'
    out = [f'<p>Start configuration ({html.escape(", ".join(summary.joint_names))}): ({q0}) deg'
           + (f', IK branch <b>{html.escape(summary.start_branch)}</b>' if summary.start_branch else '') + '.</p>']
    plan = _plan_record(summary) or None
    if isinstance(plan, dict) and isinstance(plan.get('program'), dict):
        prog = plan['program']
        rows = ''.join(f'<tr><td>{html.escape(str(s.get("name")))}</td><td>{html.escape(str(s.get("branch")))}</td>'
                       f'<td>{html.escape(str(s.get("reason")))}</td></tr>' for s in prog.get('seams', []))
        out.append(f'<p>Planned by <code>rv12l program</code>: {len(prog.get("seams", []))} seams, '
                   f'{prog.get("reconfigurations")} reconfigurations between them (each seam\'s best start alone: '
                   f'{prog.get("greedy_reconfigurations")}), {float(prog.get("duration_s", 0)):.2f} s; the seams are '
                   f'shaded in the figures, the air moves white.</p><table><tr><th>seam</th><th>start branch</th>'
                   f'<th>why</th></tr>{rows}</table>')
    elif isinstance(plan, dict):
        text = (f'Planned by <code>rv12l plan</code> from branch <b>{html.escape(str(plan.get("start_branch")))}</b>, '
                f'verdict <b>{html.escape(str(plan.get("verdict")))}</b>.')
        rec = plan.get('recommendation')
        if isinstance(rec, dict) and rec.get('branch'):
            q = ' '.join(f'{v:g}' for v in rec.get('q0_deg') or [])
            text += (f' Advisor: start on <b>{html.escape(rec["branch"])}</b> '
                     f'(<code>rv12l plan ... --initial {html.escape(q)}</code>): {html.escape(str(rec.get("reason")))}')
        elif isinstance(rec, dict):
            text += f' Advisor: no start recommended ({html.escape(str(rec.get("reason")))}).'
        out.append(f'<p>{text}</p>')
    return ''.join(out)


def _plan_record(summary: ReplaySummary) -> dict:
    """The planner's account a bag of `rv12l plan -o` or `rv12l program -o` (or its replay)
    carries, or {}."""
    import json

    from rv12l_dynamics.bags.replay import PLAN_KEY, bag_custom_data

    try:
        plan = json.loads(bag_custom_data(summary.bag).get(PLAN_KEY) or 'null')
    except ValueError:
        return {}
    return plan if isinstance(plan, dict) else {}


def write_report(summary: ReplaySummary, out_dir: str | Path | Target, title: str | None = None,
                 force: bool = False) -> dict[str, Path]:
    """Write the report of a replay made with ReplayOptions(record=True) into out_dir (a path,
    or a Target from check_report_dir).

    Written into a temporary folder beside out_dir and renamed when complete, marked with
    outputs.REPORT_MARKER. Returns file name -> path ('html' is the page).

    Raises:
        ReportError: nothing to plot. outputs.OutputError: out_dir refused.
        outputs.WriteFailed: the disk refused the report.
    """
    series = summary.series
    if series is None:
        raise ReportError('the replay kept no series: replay with ReplayOptions(record=True)')
    if len(series.t_s) == 0:
        raise ReportError(f'bag {summary.bag} produced no torque commands: nothing to plot')
    target = check_report_dir(out_dir, force)
    out_dir = target.path
    program = _plan_record(summary).get('program')
    spans = ()
    if isinstance(program, dict):
        offset = float(program.get('time_offset_s', 0.0))
        spans = [(seg['start_s'] + offset, seg['end_s'] + offset) for seg in program.get('segments', [])
                 if seg.get('kind') == 'seam']
    title = title or (f'Program {summary.bag.name}' if spans else f'Seam {summary.bag.name}')
    with staged(target, directory=True) as tmp:
        (tmp / REPORT_MARKER).write_text('written by rv12l_dynamics (rv12l report); --force may replace this '
                                         'folder while it holds only the report\'s files\n', encoding='utf-8')
        images = figures(series, title, tmp, spans)
        write_series_csv(series, tmp / 'series.csv')
        events = event_rows(series)
        with (tmp / 'events.csv').open('w', newline='', encoding='utf-8') as f:
            w = csv.DictWriter(f, fieldnames=['t_s', 'kind', 'joint', 'severity', 'magnitude', 'threshold',
                                              'unit', 'cause'])
            w.writeheader()
            w.writerows(events)
        (tmp / 'report.html').write_text(_html(summary, title, images, events), encoding='utf-8')
    files = {name: out_dir / name for name in FILES}
    files.update({name: out_dir / name for name in OPTIONAL_FILES if name in images})
    files['html'] = out_dir / 'report.html'
    return files
