"""A user's own effect, registered from a model specification (``effect_files``) with no edit of
warpdem: stalk-stalk rolling friction rising with moisture,

    mu_r(H) = mu_r0 + slope * H,   H = moisture / 100 (dry basis, the paper's Eq. 1),

a property law (it changes the pair parameters of the scene for the test's moisture before the
scene is built). It is the classic look-alike of cohesion on an angle-of-repose test
(``docs/calibration.md`` §6.3): with one test type the diagnosis must call the two
indistinguishable; the plate-drawing test separates them.
"""

import dataclasses

from warpdem.effects import Effect, Parameter


def _apply(scene, params, conditions):
    h = float(conditions.get("moisture", 0.0)) / 100.0
    key = ("stalk", "stalk")
    inter = scene.interactions[key]
    mu = max(inter.rolling_friction + params["slope"] * h, 0.0)
    scene.interactions[key] = dataclasses.replace(inter, rolling_friction=mu)


MOISTURE_ROLLING_FRICTION = Effect(
    name="moisture_rolling_friction",
    kind="property",
    parameters=(
        Parameter("slope", "1/(unit moisture)", 0.0, (0.0, 0.3), (-1.0, 1.0), "d mu_r / dH (stalk-stalk)"),
    ),
    description="Stalk-stalk rolling friction rising with moisture, mu_r(H) = mu_r0 + slope H",
    source="studies/hidden_effect (example of a user effect); docs/calibration.md §4",
    apply=_apply,
    tags=("moisture", "rolling"),
)
