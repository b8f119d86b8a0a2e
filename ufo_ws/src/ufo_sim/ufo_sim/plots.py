"""The paper's flight figures as PNGs: position against setpoint, position error, V_s."""

from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402


def plot_flight(out: Path, times: np.ndarray, positions: np.ndarray, setpoint_times: np.ndarray,
                setpoints: np.ndarray, state_times: np.ndarray, v_s: np.ndarray) -> list:
    """Writes position.png, error.png and lyapunov.png to ``out``; returns their paths.

    ``times`` (K,) s of flight with ``positions`` (K, 3) m (ground truth), ``setpoint_times``
    (L,) with ``setpoints`` (L, 3) m, ``state_times`` (J,) with ``v_s`` (J,) = s's/2.
    """
    out = Path(out)
    written = []
    flying = times >= 0.0
    t, p = times[flying], positions[flying]
    sp_sel = setpoint_times >= 0.0
    st, sp = setpoint_times[sp_sel], setpoints[sp_sel]

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 6))
    for k, axis in enumerate('xyz'):
        axes[k].plot(t, p[:, k], label='ground truth', color='tab:green')
        axes[k].plot(st, sp[:, k], '--', label='setpoint', color='black')
        axes[k].set_ylabel(f'{axis} (m)')
        axes[k].grid(alpha=0.3)
    axes[0].legend(loc='upper right')
    axes[-1].set_xlabel('time of flight (s)')
    fig.suptitle('Position against setpoint')
    written.append(_save(fig, out / 'position.png'))

    fig, ax = plt.subplots(figsize=(8, 4))
    if st.size and t.size:
        index = np.clip(np.searchsorted(st, t, side='right') - 1, 0, st.size - 1)
        error = (p - sp[index]) * 100.0
        for k, axis in enumerate('xyz'):
            ax.plot(t, error[:, k], label=axis)
    ax.axvspan(20, 50, color='tab:green', alpha=0.08, label='20-50 s')
    ax.axvspan(50, 110, color='tab:red', alpha=0.08, label='50-110 s')
    ax.set_xlabel('time of flight (s)')
    ax.set_ylabel('position error (cm)')
    ax.grid(alpha=0.3)
    ax.legend(loc='upper right')
    written.append(_save(fig, out / 'error.png'))

    fig, ax = plt.subplots(figsize=(8, 4))
    selected = state_times >= 0.0
    if np.any(selected):
        ax.semilogy(state_times[selected], np.maximum(v_s[selected], 1e-9), color='gray',
                    alpha=0.5, label='$V_s$')
        window = max(1, int(np.sum(selected) / 100))
        smooth = np.convolve(v_s[selected], np.ones(window) / window, mode='same')
        ax.semilogy(state_times[selected], np.maximum(smooth, 1e-9), color='tab:blue',
                    label='$V_s$ low-pass')
    ax.set_xlabel('time of flight (s)')
    ax.set_ylabel(r'$V_s = \frac{1}{2} s^T s$')
    ax.grid(alpha=0.3, which='both')
    ax.legend(loc='upper right')
    written.append(_save(fig, out / 'lyapunov.png'))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
