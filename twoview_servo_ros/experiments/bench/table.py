"""The bench's printed table: each figure beside its target."""
from __future__ import annotations

import math
from typing import Optional

from .fronts import STAGES

# The targets printed next to the figures (the acceptance figures).
TARGETS = {
    'per_frame_median_ms': 15.0,     # vision + control at 640x480, one core
    'speedup_vs_baseline': 3.0,      # at equal or better accuracy
    'speedup_vs_strong': 1.25,       # the strong baseline, epipole errors no worse
    'ros_latency_median_ms': 25.0,   # at 30 Hz, no backlog
    'ros_latency_p99_ms': 50.0,
    'sim_real_time_factor': 1.0,     # 10 Hz camera, 640x480
}


def _check(ok: Optional[bool]) -> str:
    return '' if ok is None else ('ok' if ok else 'MISS')


def print_table(r: dict) -> None:
    """The figures with the targets beside them."""
    T = TARGETS
    ours, base = r['per_frame_ms'], r['baseline_per_frame_ms']
    acc_o, acc_b = r['accuracy']['ours'], r['accuracy']['baseline']
    rows = [('vision+control ms/frame (median)', f"{ours['median']:.1f}",
             f"{base['median']:.1f}", f"<= {T['per_frame_median_ms']:g}",
             _check(ours['median'] <= T['per_frame_median_ms'])),
            ('vision+control ms/frame (p99)', f"{ours['p99']:.1f}", f"{base['p99']:.1f}", '',
             ''),
            ('speedup vs baseline', f"{r['speedup_vs_baseline']:.2f}x", '',
             f">= {T['speedup_vs_baseline']:g}x",
             _check(r['speedup_vs_baseline'] >= T['speedup_vs_baseline']))]
    for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
        k = f'{key}_median_abs_error'
        rows.append((f'|{key}| error (median)', f'{acc_o[k]:.3g}', f'{acc_b[k]:.3g}',
                     '<= baseline', _check(acc_o[k] <= acc_b[k])
                     if math.isfinite(acc_o[k]) and math.isfinite(acc_b[k]) else ''))
    for k in ('f_valid_fraction', 'h_valid_fraction'):
        rows.append((k, f'{acc_o[k]:.2f}', f'{acc_b[k]:.2f}', '', ''))
    sb = r.get('strong_baseline')
    if sb:
        rows.append(('strong baseline ms/frame (median, p99)',
                     f"{ours['median']:.1f}", f"{sb['per_frame_ms']['median']:.1f} "
                     f"/ {sb['per_frame_ms']['p99']:.0f}", '', ''))
        rows.append(('speedup vs strong baseline', f"{sb['speedup']:.2f}x", '',
                     f">= {T['speedup_vs_strong']:g}x",
                     _check(sb['speedup'] >= T['speedup_vs_strong'])))
        ac = sb['accuracy_common']
        for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33', 'h13_px_fitted', 'h33_fitted'):
            k = f'{key}_median_abs_error'
            a_o, a_s = ac['ours'][k], ac['strong'][k]
            ok = a_o <= a_s if math.isfinite(a_o) and math.isfinite(a_s) else None
            rows.append((f'|{key}| common, vs strong', f'{a_o:.3g}', f'{a_s:.3g}',
                         '<= strong' if key.startswith('e_') else '', _check(ok)
                         if key.startswith('e_') else ''))
        rows.append(('common frames (F / H), vs strong', f"{sb['common_frames']}",
                     f"{sb['common_frames_h']}", '', ''))
    bc = r.get('baseline_common')
    if bc:
        for key in ('e_cx_px', 'e_tx_px', 'h13_px', 'h33'):
            k = f'{key}_median_abs_error'
            rows.append((f'|{key}| common, vs tutorial', f"{bc['accuracy_common']['ours'][k]:.3g}",
                         f"{bc['accuracy_common']['tutorial'][k]:.3g}", '', ''))
    fe = r['final_error_m']
    if math.isfinite(fe['ours']):
        rows.append((f"final error m ({r['closed_loop']['kind']} loop)", f"{fe['ours']:.3f}",
                     f"{fe['baseline']:.3f}", '<= baseline', _check(fe['ours'] <= fe['baseline'])))
    print(f"{'figure':<38}{'ours':>12}{'baseline':>12}{'target':>14}{'':>6}")
    for name, a, b, t, c in rows:
        print(f'{name:<38}{a:>12}{b:>12}{t:>14}{c:>6}')
    strong = (r.get('strong_baseline') or {}).get('stages_ms')
    print(f"{'stage (median ms)':<38}{'ours':>12}{'baseline':>12}"
          + (f"{'strong':>12}" if strong else ''))
    for s in STAGES:
        print(f"  {s:<36}{r['stages_ms'][s]:12.2f}{r['baseline_stages_ms'][s]:12.2f}"
              + (f'{strong[s]:12.2f}' if strong else ''))
    sim = r.get('sim')
    if sim:
        print(f"sim fps 640x480 {sim['fps_640x480']:.1f}, 320x240 {sim['fps_320x240']:.1f}; "
              f"real-time factor at {sim['camera_hz']:g} Hz {sim['real_time_factor']:.2f} "
              f"(target >= {T['sim_real_time_factor']:g}: "
              f"{_check(sim['real_time_factor'] >= T['sim_real_time_factor'])})")
    ros = r.get('ros')
    if ros and 'rates' in ros:
        for i, rr in enumerate(ros['rates']):
            lat = rr['latency_ms']
            tgt = ''
            if i == 0:
                ok = (lat['median'] <= T['ros_latency_median_ms']
                      and lat['p99'] <= T['ros_latency_p99_ms'] and not rr['backlog_growing'])
                tgt = (f" (target median <= {T['ros_latency_median_ms']:g}, p99 <= "
                       f"{T['ros_latency_p99_ms']:g}, no backlog: {_check(ok)})")
            print(f"ROS {rr['rate_hz']:g} Hz (got {rr['input_hz']:.1f}): latency median "
                  f"{lat['median']:.1f} ms, p99 {lat['p99']:.1f} ms; dropped "
                  f"{rr['dropped_frames']}/{rr['published']}; max backlog {rr['max_backlog']}; "
                  f"trend {rr['latency_trend_ms_per_s']:+.2f} ms/s{tgt}")
            print('  hops (median / p99 ms, as this process sees them): ' + ', '.join(
                f'{k} {v:.1f} / {rr["hop_latency_p99_ms"][k]:.1f}'
                for k, v in rr['hop_latency_ms'].items()))
        lr = r.get('latency_ratio')
        if lr:
            for x in lr['rates']:
                print(f"  {x['rate_hz']:g} Hz: latency / in-process compute = "
                      f"{x['latency_over_compute']['median']:.2f} (median), "
                      f"{x['latency_over_compute']['p99']:.2f} (p99); DDS overhead "
                      f"{x['dds_overhead_ms']['median']:.1f} / {x['dds_overhead_ms']['p99']:.1f}"
                      f" ms (median / p99) over a compute of {x['compute_ms']['median']:.1f} / "
                      f"{x['compute_ms']['p99']:.1f} ms")
        print('peak RSS MB: ' + ', '.join(f'{k} {v:.0f}' for k, v in ros['peak_rss_mb'].items()))
        st = ros.get('machine_stalls')
        if st:
            line = (f"machine stalls (a bare busy loop, before the nodes started): "
                    f"{st['stalls_per_s']:.1f}/s over {st['floor_ms']:g} ms, longest "
                    f"{st['longest_ms']:.0f} ms")
            if st['longest_ms'] > T['ros_latency_p99_ms']:
                line += ': longer than the p99 target on their own'
            print(line)
    elif ros:
        print(f"ROS: skipped ({ros.get('skipped')})")
    prof = r.get('profile')
    if prof:
        for name, rows_p in prof.items():
            print(f'hot spots, {name} (own ms/frame):')
            for row in rows_p[:8]:
                print(f"  {row['own_ms_per_frame']:8.2f}  {row['function']}")
