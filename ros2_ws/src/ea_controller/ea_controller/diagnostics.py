"""The controller's diagnostics: the vector each control step fills (``D_*`` indices) and its wire form.

controller/diagnostics is a DiagnosticArray of KeyValues (floats as exact ``repr``); the ROS-free loop
records the same vector, so a bag and a core record carry identical diagnostics.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from ea_bag.codec import encode_diagnostics

# The controller's diagnostics vector (Controller.diagnostics; the values of controller/diagnostics).
D_DET_CORRELATION = 0  # det Σ̄ (NaN without a valid Σ)
D_DELTA_NORM = 1  # ‖Δ(η)‖ applied (0 in baseline mode)
D_EA = 2  # 1.0 in EA mode, 0.0 in baseline
D_SATURATED = 3  # 1.0 when some rotor of the unsaturated command left [0, T_max]
D_RHO_VV_MEAN, D_RHO_VV_MAX = 4, 5  # mean / max |ρ| over the velocity-velocity off-diagonal pairs of Σ̄
D_RHO_VW_MEAN, D_RHO_VW_MAX = 6, 7  # ... over the 9 velocity-rate entries
D_RHO_WW_MEAN, D_RHO_WW_MAX = 8, 9  # ... over the rate-rate off-diagonal pairs
D_EA_CHANGE = 10  # 10..13: ĝ^† Δ applied, per channel (thrust [N], τx, τy, τz [N m]); 0 in baseline
D_THRUST_CAPPED = 14  # 1.0 when the flatness law capped |f_des| (max_thrust_fraction)
D_GAIN_SCALE = 15  # parametric awareness: the gain scale s(η) applied (1.0 otherwise)
DIAGNOSTICS_SIZE = 16


#: KeyValue names of controller/diagnostics, in order, with the diagnostics-vector index they carry.
DIAGNOSTIC_KEYS: tuple[tuple[str, int], ...] = (
    ("det_corr", D_DET_CORRELATION), ("delta_norm", D_DELTA_NORM),
    ("rho_vv_mean", D_RHO_VV_MEAN), ("rho_vv_max", D_RHO_VV_MAX), ("rho_vw_mean", D_RHO_VW_MEAN),
    ("rho_vw_max", D_RHO_VW_MAX), ("rho_ww_mean", D_RHO_WW_MEAN), ("rho_ww_max", D_RHO_WW_MAX),
    ("ea_change_thrust", D_EA_CHANGE), ("ea_change_tau_x", D_EA_CHANGE + 1), ("ea_change_tau_y", D_EA_CHANGE + 2),
    ("ea_change_tau_z", D_EA_CHANGE + 3), ("gain_scale", D_GAIN_SCALE),
)
FLAG_KEYS: tuple[tuple[str, int], ...] = (("saturated", D_SATURATED), ("thrust_capped", D_THRUST_CAPPED))


def encode_controller_diagnostics(stamp_ns: int, diagnostics: np.ndarray) -> bytes:
    """controller/diagnostics of one control step: every value of the diagnostics vector, floats as repr (exact)."""
    mode = "ea" if diagnostics[D_EA] > 0.5 else "baseline"
    pairs = [(key, repr(float(diagnostics[index]))) for key, index in DIAGNOSTIC_KEYS]
    pairs.insert(2, ("mode", mode))
    pairs += [(key, "true" if diagnostics[index] > 0.5 else "false") for key, index in FLAG_KEYS]
    return encode_diagnostics(stamp_ns, "controller", mode, "ea_controller", 0, pairs)


def diagnostics_vector(values: Mapping[str, str]) -> np.ndarray:
    """The diagnostics vector of decoded controller/diagnostics KeyValues (NaN for keys an older bag lacks)."""
    out = np.full(DIAGNOSTICS_SIZE, np.nan)
    for key, index in DIAGNOSTIC_KEYS:
        if key in values:
            out[index] = float(values[key])
    for key, index in FLAG_KEYS:
        if key in values:
            out[index] = 1.0 if values[key] == "true" else 0.0
    out[D_EA] = 1.0 if values.get("mode") == "ea" else 0.0
    return out


