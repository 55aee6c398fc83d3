"""The scenario catalogue: the paper's figures 11 and 13-19, the pulsation runs, and their specs.

Plain data: :data:`CATALOGUE` lists the :class:`~harness.experiments.spec.Scenario`
definitions in order; :mod:`harness.experiments.scenarios` indexes them by
name and runs them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from ecu.electric import ElectricControllerParams
from ecu.lambda_pi import LambdaPIParams
from ecu.softlanding import TighteningParams
from harness.analysis.metrics import StepSpec

if TYPE_CHECKING:
    pass

from harness.experiments.figures import (
    AUTOFIND_ACCURACY_PCT,
    AUTOFIND_TIME_S,
    HARD_IMPACT_PCT_S,
    HOLD_PCT,
    PULSATION_DB,
    RIPPLE_FILTERED_PCT,
    RIPPLE_UNFILTERED_PCT,
    SEAL_N,
    SOFT_LANDING_BAND,
    SOFT_LANDING_IMPACT_PCT_S,
    _autofind_figures,
    _hold_figures,
    _landing_figures,
    _pulsation_figures,
)
from harness.experiments.spec import (
    FIG14_SPEC,
    EngineStep,
    FigureBound,
    Scenario,
    Step,
    XFail,
)

CATALOGUE: list[Scenario] = []

CATALOGUE.append(
    Scenario(
        "fig14",
        "electric wastegate, step 80 -> 25 % at 2400 rpm, 25 % throttle",
        (Step(0.0, 80.0), Step(0.5, 25.0)),
        1.5,
        paper_figure="14",
    )
)
CATALOGUE.append(
    Scenario(
        "fig15",
        "electric wastegate, step 20 -> 75 % at 2400 rpm, 25 % throttle",
        (Step(0.0, 20.0), Step(0.5, 75.0)),
        1.5,
        paper_figure="15",
    )
)
CATALOGUE.append(
    Scenario(
        "fig16",
        "electric wastegate, a sequence of steps at 3000 rpm, 25 % throttle",
        (
            Step(0.0, 30.0),
            Step(0.5, 70.0),
            Step(1.0, 45.0),
            Step(1.5, 85.0),
            Step(2.0, 20.0),
            Step(2.5, 60.0),
            Step(3.0, 35.0),
        ),
        3.5,
        engine_rpm=3000.0,
        paper_figure="16",
    )
)

# vacuum wastegate: figs. 17-19 with the lambda-tuned PI (eq. 19/20) for each
# lam of the paper, and the same steps with the direction-aware controller.
# The paper sets no limits for these; the bench's (VACUUM_SPECS) are absolute bounds the
# direction-aware controller meets, and the lambda PI's known shortfalls are expected
# failures with their figures (VACUUM_XFAILS, measured on units 1-3).
VACUUM_LAMBDAS = (0.6, 0.8, 1.0, 1.5)
FIG19_STEPS = (
    Step(0.0, 30.0),
    Step(1.0, 70.0),
    Step(2.5, 45.0),
    Step(4.0, 85.0),
    Step(5.5, 20.0),
    Step(7.0, 60.0),
    Step(8.5, 35.0),
)
# Bounds, against the direction-aware controller's worst on units 1-3 (its margin in brackets):
# fig. 17 (closing): overshoot 3.5 % (2.28: 1.2), settling 0.8 s (0.51: 0.29), steady-state error
#   0.35 % (0.24: 0.11), first reach 1.5 s (0.90: 0.6; the paper's PI about 0.75 s);
# fig. 18 (opening): overshoot 6 % (0.25; lam = 1.5 overshoots 5.1 % on unit 1, within it), settling
#   0.8 s (0.65: 0.15), steady-state error 0.15 % (0.077: 0.07); no first reach: a response settling
#   from one side (the direction-aware law, lam = 1.5 on units 2 and 3) reaches the demand late or never
#   while inside the band;
# fig. 19 (sequence, every step): overshoot 20 % (17.1 on unit 1's 20 -> 60: 2.9), settling 1.4 s
#   (1.26: 0.14), steady-state error 0.5 % (0.42: 0.08).
# ``python -m harness.experiments.vacuum_figures [seed]`` prints the figures.
VACUUM_SPECS = {
    "17": StepSpec(overshoot_pct=3.5, settling_s=0.8, steady_state_error_pct=0.35, first_reach_s=1.5),
    "18": StepSpec(overshoot_pct=6.0, settling_s=0.8, steady_state_error_pct=0.15),
    "19": StepSpec(overshoot_pct=20.0, settling_s=1.4, steady_state_error_pct=0.5),
}
# The lambda PI's shortfalls against them, as measured on units 1/2/3 (seeds 1-3).  Closing (fig. 17)
# it overshoots and settles slowly for every lam (the integral winds up during the slow closing), and
# lam = 1.5 leaves a steady-state error; opening (fig. 18) it overshoots up to 42 % of the step onto the
# open stop for lam <= 1 (the kick meets the high gain near closed), settles in 1.1-2.5 s or not at all
# and leaves up to 2.5 % error.  ``seeds``: the rows that fail on some units only.
VACUUM_XFAILS: dict[str, tuple[XFail, ...]] = {
    "fig17-l0.6": (
        XFail("overshoot_pct", "4.38 / 4.64 / 5.04 % on units 1/2/3"),
        XFail("settling_s", "1.21 / 1.28 / 1.33 s on units 1/2/3"),
    ),
    "fig17-l0.8": (
        XFail("overshoot_pct", "5.57 / 5.56 / 6.07 % on units 1/2/3"),
        XFail("settling_s", "1.42 / 1.56 / 1.61 s on units 1/2/3"),
    ),
    "fig17-l1.0": (
        XFail("overshoot_pct", "6.39 / 6.28 / 6.78 % on units 1/2/3"),
        XFail("settling_s", "1.66 / 1.81 / 1.86 s on units 1/2/3"),
    ),
    "fig17-l1.5": (
        XFail("overshoot_pct", "7.85 / 7.35 / 8.03 % on units 1/2/3"),
        XFail("settling_s", "2.17 / 2.37 / 2.46 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.49 / 0.90 / 1.11 % on units 1/2/3"),
    ),
    "fig18-l0.6": (
        XFail("overshoot_pct", "40.27 / 26.20 / 29.17 % on units 1/2/3"),
        XFail("settling_s", "1.96 / 2.02 / 2.12 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.23 / 0.37 / 0.49 % on units 1/2/3"),
    ),
    "fig18-l0.8": (
        XFail("overshoot_pct", "41.56 / 23.25 / 31.49 % on units 1/2/3"),
        XFail("settling_s", "2.47 / inf / inf s on units 1/2/3"),
        XFail("steady_state_error_pct", "1.27 / 1.35 / 1.84 % on units 1/2/3"),
    ),
    "fig18-l1.0": (
        XFail("overshoot_pct", "41.80 / 7.79 / 14.78 % on units 1/2/3"),
        XFail("settling_s", "inf / 2.46 / inf s on units 1/2/3"),
        XFail("steady_state_error_pct", "2.48 / 1.14 / 2.54 % on units 1/2/3"),
    ),
    "fig18-l1.5": (
        XFail("settling_s", "1.14 / 2.06 / 1.96 s on units 1/2/3"),
        XFail("steady_state_error_pct", "0.54 / 0.67 / 0.59 % on units 1/2/3"),
    ),
    "fig19-l0.8": (
        XFail("settling_s", "inf / inf / inf s on units 1/2/3", step=1),
        XFail("steady_state_error_pct", "1.14 / 1.80 / 2.15 % on units 1/2/3", step=1),
        XFail("settling_s", "inf / 1.48 / inf s on units 1/2/3", step=2),
        XFail("steady_state_error_pct", "0.53 / 0.58 / 0.77 % on units 1/2/3", step=2),
        XFail("overshoot_pct", "30.70 / 13.26 / 15.28 % on units 1/2/3", step=4, seeds=(1,)),
        XFail("settling_s", "inf / 1.13 / 1.15 s on units 1/2/3", step=4, seeds=(1,)),
        XFail("steady_state_error_pct", "2.90 / 0.59 / 0.86 % on units 1/2/3", step=4),
        XFail("settling_s", "inf / inf / inf s on units 1/2/3", step=5),
        XFail("steady_state_error_pct", "1.89 / 3.26 / 3.81 % on units 1/2/3", step=5),
        XFail("settling_s", "inf / 1.34 / 1.31 s on units 1/2/3", step=6, seeds=(1,)),
        XFail("steady_state_error_pct", "0.65 / 0.43 / 0.42 % on units 1/2/3", step=6, seeds=(1,)),
    ),
}
for _what, _fig, _steps, _dur, _rpm, _thr in (
    ("step 20 -> 75 % at 2400 rpm, 30 % throttle", "17", (Step(0.0, 20.0), Step(0.5, 75.0)), 3.0, 2400.0, 30.0),
    ("step 85 -> 25 % at 2400 rpm, 30 % throttle", "18", (Step(0.0, 85.0), Step(0.5, 25.0)), 3.0, 2400.0, 30.0),
    ("a sequence of steps at 3000 rpm, 25 % throttle", "19", FIG19_STEPS, 10.0, 3000.0, 25.0),
):
    for _lam in VACUUM_LAMBDAS if _fig != "19" else (0.8,):
        CATALOGUE.append(
            Scenario(
                f"fig{_fig}-l{_lam}",
                f"vacuum wastegate, {_what}, lambda PI, lam = {_lam}",
                _steps,
                _dur,
                actuator="vacuum",
                controller="lambda-pi",
                controller_params=LambdaPIParams(lam=_lam),
                engine_rpm=_rpm,
                throttle_pct=_thr,
                spec=VACUUM_SPECS[_fig],
                xfail=VACUUM_XFAILS.get(f"fig{_fig}-l{_lam}", ()),
                paper_figure=_fig,
            )
        )
    CATALOGUE.append(
        Scenario(
            f"fig{_fig}-da",
            f"vacuum wastegate, {_what}, direction-aware controller",
            _steps,
            _dur,
            actuator="vacuum",
            controller="direction-aware",
            engine_rpm=_rpm,
            throttle_pct=_thr,
            spec=VACUUM_SPECS[_fig],
            xfail=VACUUM_XFAILS.get(f"fig{_fig}-da", ()),
            paper_figure=_fig,
        )
    )

# electric wastegate features: auto-find (fig. 11), soft-landing and
# tightening (fig. 13), the eq. (13) pulsation filter on and off.  fig14,
# fig15 and fig16 above run with all features on: they are the ECU's defaults.
# Each judges figures of its own, read off the trace and the unit's truth
# (which the harness knows and the ECU does not).


CATALOGUE.append(
    Scenario(
        "fig11",
        "electric wastegate, auto-find of the end stops at start-up (engine idling), then 50 % and a step to 20 %",
        (Step(0.0, 50.0), Step(1.0, 20.0)),
        2.0,
        engine_rpm=800.0,
        throttle_pct=5.0,
        paper_figure="11",
        bench={"calibration": "autofind", "start_pct": 0.0},  # de-energised, the spring holds it open
        judge=_autofind_figures,
        figures=(
            FigureBound("stop_closed_error_pct", "% travel", -AUTOFIND_ACCURACY_PCT, AUTOFIND_ACCURACY_PCT),
            FigureBound("stop_open_error_pct", "% travel", -AUTOFIND_ACCURACY_PCT, AUTOFIND_ACCURACY_PCT),
            FigureBound("learning_time_s", "s", *AUTOFIND_TIME_S),
            # the steps wait for the find and no longer (Learn_Duration is in 1 ms: a period either way)
            FigureBound("steps_start_after_find_s", "s", -0.002, 0.05),
        ),
    )
)

NO_TIGHTENING = TighteningParams(tighten_pct=0.0)  # the closed-demand sequence, no extra PWM on the seat
_IMPACT_SOFT = FigureBound("impact_speed_pct_s", "%/s", 1.0, SOFT_LANDING_IMPACT_PCT_S)
_LANDING_BAND = (
    FigureBound("landing_pwm_min_pct", "% PWM", SOFT_LANDING_BAND[0] - 1e-6, SOFT_LANDING_BAND[1]),
    FigureBound("landing_pwm_max_pct", "% PWM", SOFT_LANDING_BAND[0], SOFT_LANDING_BAND[1] + 1e-6),
    FigureBound("landing_time_s", "s", 0.03, 0.5),  # it did act, for at least 30 ms
)
_SEALED = (FigureBound("seal_force_n", "N", SEAL_N, math.inf), FigureBound("sealed", "", 1.0, 1.0))
_LEAKS = (FigureBound("seal_force_n", "N", 0.0, SEAL_N), FigureBound("sealed", "", 0.0, 0.0))
for _name, _what, _params, _figures in (
    ("fig13", "soft-landing and tightening", ElectricControllerParams(), (_IMPACT_SOFT, *_LANDING_BAND, *_SEALED)),
    (
        "fig13-nosl",
        "tightening, no soft-landing",
        ElectricControllerParams(soft_landing=None),
        (FigureBound("impact_speed_pct_s", "%/s", HARD_IMPACT_PCT_S, math.inf), *_SEALED),
    ),
    (
        "fig13-notight",
        "soft-landing, no tightening",
        ElectricControllerParams(tightening=NO_TIGHTENING),
        (*_LANDING_BAND, *_LEAKS),  # it stops short of the seat: no contact, no impact
    ),
):
    CATALOGUE.append(
        Scenario(
            _name,
            f"electric wastegate, closed demanded from 20 %: {_what} at 2400 rpm, 25 % throttle",
            (Step(0.0, 20.0), Step(0.5, 100.0)),
            2.5,
            controller_params=_params,
            spec=None,  # landing and sealing, not a position step: the figures are the spec
            paper_figure="13",
            judge=_landing_figures,
            figures=_figures,
        )
    )
for _rpm in (2400.0, 3000.0):
    for _on in (True, False):
        CATALOGUE.append(
            Scenario(
                f"pulsation{int(_rpm)}{'' if _on else '-off'}",
                f"electric wastegate, step 80 -> 25 % at {int(_rpm)} rpm, 25 % throttle, pulsation filter "
                + ("on" if _on else "off"),
                (Step(0.0, 80.0), Step(0.5, 25.0)),
                2.5,
                engine_rpm=_rpm,
                spec=FIG14_SPEC if _on else None,  # off, the spec is not claimed
                paper_figure="14",
                ecu={} if _on else {"pulsation": None},
                judge=_pulsation_figures,
                reference=f"pulsation{int(_rpm)}-off" if _on else None,
                figures=(
                    (
                        FigureBound("ripple_pct", "% PWM rms", 0.0, RIPPLE_FILTERED_PCT),
                        FigureBound("ripple_off_pct", "% PWM rms", RIPPLE_UNFILTERED_PCT, math.inf),
                        FigureBound("ripple_reduction_db", "dB", PULSATION_DB, math.inf),
                        FigureBound("filter_flag", "", 1.0, 1.0),
                    )
                    if _on
                    else (
                        FigureBound("ripple_pct", "% PWM rms", RIPPLE_UNFILTERED_PCT, math.inf),
                        FigureBound("filter_flag", "", 0.0, 0.0),
                    )
                ),
            )
        )
CATALOGUE.append(
    Scenario(
        "small3000",
        "electric wastegate, small steps 30 -> 40 -> 30 % at 3000 rpm, 25 % throttle, pulsation filter on",
        (Step(0.0, 30.0), Step(0.5, 40.0), Step(1.0, 30.0)),
        1.5,
        engine_rpm=3000.0,
        paper_figure="14",
    )
)
CATALOGUE.append(
    Scenario(
        "pulsation-ramp",
        "electric wastegate, holding 50 % while the engine ramps 2400 -> 3000 rpm: the filter retunes",
        (Step(0.0, 50.0), Step(2.5, 30.0)),
        3.5,
        engine_steps=(EngineStep(0.5, 3000.0, 25.0, ramp_rpm_s=500.0),),
        judge=_hold_figures,
        figures=(FigureBound("hold_deviation_pct", "%", 0.0, HOLD_PCT),),
    )
)
