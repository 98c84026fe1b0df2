"""The paper's claims that docs/claims.md examines, in the paper's order, each quoted from its LaTeX source.

A :class:`Claim` names the labels it is about (the first one places it in the paper: the claims are listed in the
order of their first label's ``\\label{}`` in the source), quotes the sentences that make it (verbatim LaTeX, so a
reader can find them; ``test_analysis_claims.py`` checks every quote against the source when it is at hand) and
says what we fly or compute for it. The verdicts themselves are generated from the data
(:mod:`ea_analysis.claims_verdicts`); nothing here is a result. ROS-free.
"""

from __future__ import annotations

from dataclasses import dataclass

PAPER_SOURCE = "/work/shared/paper/000_59804d95a3d850b9.txt"
"""Where the paper's LaTeX source was read (Engelsman & Klein 2026; not part of this repository)."""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: its key (the verdict's), title, labels, verbatim quotes, our experiment and a short
    name for one-line summaries (the README's)."""

    key: str
    title: str
    labels: tuple[str, ...]
    quotes: tuple[str, ...]
    experiment: str
    short: str = ""


CLAIMS: tuple[Claim, ...] = (
    Claim("separation", "Certainty equivalence breaks down: the estimation and tracking errors couple",
          ("prop:fallacy", "Cor:lower_bound"),
          ("demonstrating the ``Fallacy'' that closed-loop dynamics can be partitioned into independent subsystems.",
           "Treating state acquisition as a purely deterministic process implicitly invokes a separation principle"),
          "Per flight, with ε = ε̂ + x̃ (world position): the ratio ‖ε‖² / (‖ε̂‖² + ‖x̃‖²) of the time means and the "
          "normalized cross term E[ε̂ᵀx̃] / √(E‖ε̂‖² E‖x̃‖²); under linear separation (an unbiased optimal estimate is "
          "orthogonal to its error) the cross term is 0 and the ratio 1. Against the lemniscate period (46.3 → 10 s) "
          "from the three RMSEs of every committed sweep flight (they fix the ratio exactly), and against the "
          "position-fix rate (10, 5, 2, 1 Hz at T = 10 s) from flights flown here with their records. The ratio "
          "'leaves' [0.9, 1.1] in a cell when its 95 % interval lies outside that band.",
          short="the separation of the errors (prop:fallacy)"),
    Claim("tube", "The invariant error tube and the perception limit",
          ("Cor:lower_bound", "Prop:uub", "cor:tube", "thm:thickness", "fig:stab", "fig:phase"),
          ("even under ideal tracking ($\\boldsymbol{\\epsilon} \\to \\mathbf{0}$), the perceived error is "
           "lower-bounded by the residual",
           "Trajectories entering $\\mathcal{T}_{\\epsilon} (t)$ remain confined for all future time, establishing "
           "the practical stability of the closed-loop system.",
           "In the high-gain limit ($\\rho \\to \\infty$), the tube thickness converges to the negative perception "
           "floor"),
          "On the flights flown here (paper_text, flatness law): the perception limit eq:lower_bound and the tube's "
          "inner boundary ‖x̃‖ ≤ ‖ε̂‖ at every control step (ε̂, x̃: world position and velocity), λ from the flatness "
          "law's error dynamics with Q = I, μ and d the smallest constants that make eq:V_dot_neg hold on the flight "
          "(the paper gives none), γ(t), ρ and the fraction of time inside the tube and with an empty tube.",
          short="the error tube (cor:tube)"),
    Claim("agnostic", "The EA formulation is filtering-agnostic (Table t:paradigms)",
          ("t:paradigms", "def:aware"),
          ("The formulation remains filtering-agnostic while preserving general applicability to smooth, "
           "underactuated nonlinear systems.",),
          "The paradigms study (docs/paradigms.md, results/paradigms/cells.csv): EA's effect in the paper's form "
          "with every filter (EKF, UKF, IEKF), law and kind of awareness, and whether it is the same with every "
          "filter.",
          short="filtering-agnostic EA (t:paradigms)"),
    Claim("trajectories", "Trajectories and states, baseline vs EA",
          ("fig:lemni_1", "fig:states_1", "fig:lemni_sub"),
          ("As observed, the true and estimated trajectories remain closely matched, exhibiting only a slight "
           "divergence from the reference path toward the end of the cycle.",
           "Yet, a distinct performance gap emerges and widens monotonically with respect to $\\mathrm{v}_{\\xi}$."),
          "The same figures from our flights (seed 0, one per preset): T = 46.3 s baseline (fig:lemni_1, "
          "fig:states_1), T = 30, 20, 15, 10 s baseline and EA (fig:lemni_sub); the gap from the committed sweep: "
          "EA's effect on the true tracking RMSE in the paper's form per period.",
          short="a gap widening with speed (fig:lemni_sub)"),
    Claim("errors_control", "Estimation errors stay bounded; EA saturates less at lower effort",
          ("fig:comp_est_0", "fig:comp_est_1", "fig:comp_ctrl_1", "fig:comp_est_2", "fig:comp_ctrl_2"),
          ("Owing to the high update rate, estimation errors remain tightly bounded throughout the cycle; however, "
           "tracking errors progressively accumulate, particularly during the sharpest turns of the trajectory.",
           "mitigates unobservability to maintain significantly lower tracking and estimation errors.",
           "Crucially, while the baseline controller $\\boldsymbol{u}$ frequently saturates, "
           "$\\boldsymbol{u}_{\\textit{EA}}$ preserves a larger control margin at a lower total expenditure"),
          "Saturated control steps and the estimation error, baseline vs EA, from the committed sweep (20 paired "
          "seeds per period); each input's RMS and peak over its limit from flights flown here (paper_text, "
          "T = 30 s and 10 s, the paper's 3.27 and 10.64 m/s figures); the error and input figures of seed 0.",
          short="less saturation at lower effort (fig:comp_ctrl_2)"),
    Claim("load", "The load factor and the structural envelope",
          ("fig:inertial", "fig:load", "eq:load_factor"),
          ("inducing severe mechanical stress that drives the peak load factor up to ($\\| \\tilde{n} \\| \\approx "
           "1.5$).",
           "the operational load factor increases with centripetal acceleration."),
          "‖n̄‖ of eq:load_factor per control step (true state, delivered wrench) against the reference's "
          "centripetal acceleration, beside the level-turn closed form √(1 + (a_c/g)²); the peak per flight of "
          "the committed sweep, and lemniscates flown here at mean speeds 2, 5 and 8 m/s (fig:inertial), against "
          "the paper's ≈ 1.5 and its envelope (≲ 1.5 commercial, ≲ 2.3 tactical).",
          short="the load factor (fig:inertial, fig:load)"),
    Claim("rmse", "Table t:err_1: EA improves tracking by up to 40 %",
          ("t:err_1",),
          ("demonstrating consistent improvement rates in both position and orientation of up to 40\\%.",),
          "EA's effect on the true tracking RMSE in the paper's form with its paired bootstrap interval, from the "
          "committed sweep (one cycle, 20 seeds) and the paper-length study (10 cycles), against the paper's own "
          "improvement per period.",
          short="EA's tracking gain (t:err_1)"),
    Claim("awareness", "Awareness grows with speed; Σ̄ → I at hover",
          ("fig:EA_aware_1", "fig:EA_2"),
          ("As expected, uncertainty remains near zero during initial hover. Upon applying the step command, "
           "$\\det(\\overline{\\boldsymbol{\\Sigma}})$ spikes sharply in proportion to $v_y$",
           "during mild dynamics, the awareness gate matrix $\\boldsymbol{\\Delta}(\\boldsymbol{\\eta})$ vanishes "
           "as $\\overline{\\boldsymbol{\\Sigma}} \\to \\mathbf{I}$"),
          "1 − det Σ̄ (0 at Σ̄ = I) at hover (flights flown here), over the committed lemniscates against speed and "
          "at the lateral steps v_y = 2, 5, 8 m/s (20 seeds). A correlation matrix has det Σ̄ ≤ 1 with equality only "
          "at Σ̄ = I (Hadamard), so det Σ̄ → 1, not 0, as the correlations vanish.",
          short="awareness and Σ̄ → I (fig:EA_2)"),
    Claim("frequency", "Table t:err_2: up to 55.10 % in stability margins, nearly 40 % in bandwidth",
          ("t:err_2",),
          ("culminating in substantial enhancements of up to $55.10\\%$ in stability margins and nearly $40\\%$ in "
           "tracking bandwidth at the $16\\text{ m/s}$ envelope bound.",),
          "docs/frequency.md (./scripts/freq.py): per velocity of t:err_2 and per dominant channel of our "
          "linearized closed loop, EA's change of the cutoff frequency ω_c, the phase margin and the gain margin "
          "against the paper's row.",
          short="the frequency-domain gains (t:err_2)"),
    Claim("update_rate", "Dead reckoning between fixes and yaw corrections after them",
          ("fig:update_ratio",),
          ("position error drifts within these uncorrected intervals (pale red regions, indicating dead reckoning) "
           "between sparse update windows (green regions). Lower update rates exacerbate this estimation lag; these "
           "delayed corrections can induce actuator saturation",
           "highlighting aggressive corrections following update gaps."),
          "paper_text at T = 10 s with position fixes at 10, 5, 2 and 1 Hz (flown here): the estimation error and "
          "the filter's predicted std against the time since the last fix, with the textbook growth of a double "
          "integrator's variance drawn over them; |u_ψ| after a fix against the same instants at 10 Hz; the "
          "estimation error and the saturated steps against the fix rate.",
          short="the update-rate effects (fig:update_ratio)"),
)
"""The claims, in the paper's order."""


def claim(key: str) -> Claim:
    """The claim ``key``; KeyError naming the known keys otherwise."""
    for entry in CLAIMS:
        if entry.key == key:
            return entry
    raise KeyError(f"no claim {key!r}; known: {', '.join(c.key for c in CLAIMS)}")
