"""The model catalogue the catalogue tests share, built from the registries
(``jaxdrum.AZIMUTHAL_MODELS``, ``jaxdrum.AXIAL_MODELS``).

``MODELS`` is the one table of what each registered model needs from the checks that run every
model alike (in the manner of optimistix's tests over a list of solvers):

* ``program``: where its numerics are checked: ``"pairs"`` (models/test_models.py: one compiled,
  vmapped program per azimuthal model, paired with the axial model ``partner``; every axial model
  is some pair's partner) or ``"layer"`` (models/test_flowing_layer.py: the flowing-layer law's one
  program, J scaled by ``inertia``; its surfaces need the fallback tiers, see test_models.py);
* for a pair program: its lanes (``build``), the sensitivities checked against central differences
  (``sens``), the lanes made bad for the lane-isolation run (``bad``), the solver settings, and the
  model's SciPy references (tests/reference.py: ``lambda_ref``, ``surface_ref``, ``fill_ref``; for
  an axial model ``axial_ref`` and ``v_disp_chord``), each taking ``value(field)`` of one lane;
* ``out_of_range``: for every parameter the model declares, a scene value the scene check refuses
  and a text the one-line message must hold (models/test_models.py, through ``jaxdrum run``).

Importing this module checks ``MODELS`` against the registries (``check``): a registered model
with no entry, an entry for no registered model, a pair entry missing a field, an axial model in no
pair or a parameter with no out-of-range value is an error naming it, so a new model fails every
catalogue test until it has its entry, and then every catalogue test runs it without being edited.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from reference import (
    chord_distance,
    chord_fill,
    rajchenbach_angle,
    reference_chord,
    reference_end_wall,
    reference_fill_at,
    reference_flux_fill_at,
    reference_lambda,
    reference_lambda_rajchenbach,
    reference_rajchenbach_surface,
    reference_surface,
)

import jaxdrum

AZIMUTHAL: tuple[str, ...] = tuple(jaxdrum.AZIMUTHAL_MODELS)
AXIAL: tuple[str, ...] = tuple(jaxdrum.AXIAL_MODELS)
REGISTERED: tuple[str, ...] = AZIMUTHAL + AXIAL

BASE = jaxdrum.Inputs()
R, L, G = float(BASE.radius), float(BASE.length), float(BASE.gravity)
WC = math.sqrt(G / R)  # critical speed, rad/s
H_FD = 1e-4  # relative step of the central differences


# ------------------------------------------------------------------------------ lanes of the pair programs
@dataclass
class Batch:
    """Lanes (dicts of Inputs fields, SI) with tags naming the check each one serves."""

    rows: list = field(default_factory=list)
    tags: dict = field(default_factory=dict)
    info: list = field(default_factory=list)

    def add(self, tag, info=None, frac=None, **fields):
        if frac is not None:
            fields["speed"] = frac * WC
        self.rows.append(fields)
        self.info.append(info or {})
        self.tags.setdefault(tag, []).append(len(self.rows) - 1)
        return len(self.rows) - 1

    def inputs(self, rows=None) -> jaxdrum.Inputs:
        rows = self.rows if rows is None else rows
        return jaxdrum.Inputs(
            **{f: np.array([r.get(f, float(getattr(BASE, f))) for r in rows], np.float64) for f in jaxdrum.INPUT_FIELDS}
        )

    def value(self, i, f):
        return self.rows[i].get(f, float(getattr(BASE, f)))


def _add_fd(batch, tag, sens, **fields):
    """A base lane for the derivatives and its central-difference neighbours (relative step H_FD)."""
    base = batch.add(tag, {"fd": "base"}, **fields)
    for f in sens:
        v = batch.value(base, f)
        for sign in (1.0, -1.0):
            batch.add(tag + "_fd", {"fd": (base, f, sign)}, **{**batch.rows[base], f: v * (1.0 + sign * H_FD)})
    return base


def _zik_eta(lam, frac=0.6):
    """Granular viscosity (Pa s) giving Zik's Lambda = lam at this speed (Lambda is proportional to 1/eta)."""
    return float(BASE.granular_viscosity) * reference_lambda(R, frac * WC) / lam


def _raj_C(lam, frac=0.6):
    """Flux coefficient C (m^2/s) giving Lambda_R = 2 C / (omega R^2) = lam."""
    return lam * frac * WC * R * R / 2.0


def _overturn_C(frac, mu, n):
    return frac * WC * R * R / (2.0 * (math.pi / 2 - math.atan(mu)) ** n)


# ------------------------------------------------------------------------------ the catalogue
CORE_FILLS = (0.1, 0.4, 0.8)
CORE_MUS = (0.05, 0.4, 0.9)


def _build_zik_end_wall(b):
    """Zik's cross-sections (its catalogue) and the end-wall law on them (the end-wall catalogue)."""
    for frac in (0.05, 0.4, 0.7):
        for fill in CORE_FILLS:
            for mu in CORE_MUS:
                b.add("core", frac=frac, fill=fill, friction=mu)
    for frac in (0.4, 0.85):
        for fill in (0.25, 0.75):
            for tw, xi in ((50.0, 0.02), (10.0, 0.3)):
                b.add("core", frac=frac, fill=fill, wall_repose_angle=tw, wall_decay_length=xi)
    for frac, mu in ((0.4, 0.05), (0.7, 0.9)):
        for a in (0.25, 0.75):
            b.add("mirror", {"pair": (frac, mu)}, frac=frac, fill=a, friction=mu)
    for mu in (0.05, 0.9):
        for lam in (1e3, 1e4):
            b.add("limit", {"Lambda": lam, "order": 1}, fill=0.3, friction=mu, granular_viscosity=_zik_eta(lam))
    b.add("flat", fill=0.4, wall_repose_angle=math.degrees(math.atan(0.4)))  # theta_w = theta_m: flat profile
    sens = ("friction", "fill", "granular_viscosity", "wall_repose_angle", "wall_decay_length")
    _add_fd(b, "fd", sens)
    _add_fd(b, "fd", sens, frac=0.7, fill=0.25, friction=0.9, wall_repose_angle=45.0, wall_decay_length=0.1)
    for frac in (0.1, 0.5):
        for fill in (0.05, 0.5, 0.95):
            for mu in (0.0, 1.2):
                b.add("stress", frac=frac, fill=fill, friction=mu)
    for tw in (1.0, 55.0):
        for xi in (0.002, 5.0):
            for fill in (0.15, 0.85):
                b.add("stress", fill=fill, wall_repose_angle=tw, wall_decay_length=xi)


def _build_rajchenbach(b):
    for frac, lam in ((0.2, 40.0), (0.6, 5.0), (0.85, 1.5)):
        for fill in CORE_FILLS:
            for mu in CORE_MUS:
                b.add("core", frac=frac, fill=fill, friction=mu, flux_coefficient=_raj_C(lam, frac))
    for n in (0.75, 1.0):
        for fill in (0.25, 0.6):
            b.add("core", frac=0.6, fill=fill, friction=0.4, flux_coefficient=_raj_C(3.0), flux_exponent=n)
    for lam, n in ((2.0, 0.5), (3.0, 1.0)):
        for a in (0.25, 0.75):
            b.add("mirror", {"pair": (lam, n)}, fill=a, friction=0.4, flux_coefficient=_raj_C(lam), flux_exponent=n)
    for mu in (0.05, 0.9):
        for lam, n, order in ((1e2, 0.5, 2), (1e3, 0.5, 2), (1e3, 1.0, 1), (1e4, 1.0, 1)):
            b.add(
                "limit",
                {"Lambda": lam, "order": order},
                fill=0.3,
                friction=mu,
                flux_coefficient=_raj_C(lam),
                flux_exponent=n,
            )
    sens = ("friction", "fill", "flux_coefficient", "flux_exponent")
    _add_fd(b, "fd", sens)  # Table I with C = 0.15 m^2/s, n = 1/2
    _add_fd(b, "fd", sens, frac=0.85, fill=0.25, friction=0.9, flux_coefficient=0.5, flux_exponent=0.8)
    for n in (0.2, 0.5, 1.0):
        for k in (1.2, 1e3):
            for fill in (0.05, 0.95):
                for mu in (0.0, 1.5):
                    b.add(
                        "stress", fill=fill, friction=mu, flux_exponent=n, flux_coefficient=k * _overturn_C(0.6, mu, n)
                    )


def _build_chord(b):
    for fill in (0.05, 0.3, 0.5, 0.7, 0.95):
        for mu in (0.0, 0.4, 1.2):
            b.add("core", fill=fill, friction=mu)
    for mu in (0.05, 0.9):
        for a in (0.25, 0.75):
            b.add("mirror", {"pair": (mu,)}, fill=a, friction=mu)
    _add_fd(b, "fd", ("friction", "fill"))
    _add_fd(b, "fd", ("friction", "fill"), fill=0.8, friction=1.3)
    for fill in (1e-3, 0.5, 1 - 1e-3):
        for mu in (0.0, 1.0, 1.7):
            b.add("stress", fill=fill, friction=mu)


# ------------------------------------------------------------------------------ SciPy references per model
# each takes value(field) -> the lane's input (SI); lengths returned in units of R unless said
def _zik_lambda(value):
    return reference_lambda(value("radius"), value("speed"), eta=value("granular_viscosity"))


def _raj_lambda(value):
    return reference_lambda_rajchenbach(value("flux_coefficient"), value("speed"), value("radius"))


def _parabola_axial(value, surface, lam, azimuthal):
    """(V_disp, y_center) (m): Eq. [2] from the reference's features."""
    Ri, Li = value("radius"), value("length")
    return (surface["y_end"] - surface["y_mid"]) * Li / (8 * math.pi), (surface["y_mid"] + 1.0) * Ri


def _end_wall_axial(value, surface, lam, azimuthal):
    """(V_disp, y_center) (m): the end-wall law from the reference's sections."""
    Ri, Li = value("radius"), value("length")
    args = (value("wall_repose_angle"), value("wall_decay_length"), Li, Ri, [Li / 2])
    r = reference_end_wall(lam, value("friction"), value("fill"), *args, model=azimuthal)
    return r["V_disp"], float(r["y"][0])


def _chord_centre(value):
    return reference_chord(value("friction"), value("fill"))


def _parabola_v_disp_chord(value):
    """V_disp (m) of Eq. [2] on chord sections (the Lambda -> infinity limit), closed form."""
    c = _chord_centre(value)
    return (c["y_end"] - c["y_mid"]) * value("length") / (8 * math.pi)


def _end_wall_v_disp_chord(value):
    """V_disp (m) of the end-wall law on chord sections: a chord's centre-line height is d / cos(theta)."""
    Li, mu, fill = value("length"), value("friction"), value("fill")
    tm, tw, xi = math.atan(mu), math.radians(value("wall_repose_angle")), value("wall_decay_length")
    t_mid = tm + (tw - tm) / math.cosh(Li / (2 * xi))
    return value("radius") * chord_distance(fill) * (1 / math.cos(tw) - 1 / math.cos(t_mid))


# ------------------------------------------------------------------------------ the table
@dataclass(frozen=True)
class Entry:
    """What the catalogue checks need of one registered model (see the module docstring)."""

    program: str
    out_of_range: dict = field(default_factory=dict)
    partner: str | None = None
    build: object = None
    sens: tuple = ()
    bad: tuple = ()
    settings: jaxdrum.SolverSettings | None = None
    lambda_ref: object = None
    surface_ref: object = None
    fill_ref: object = None
    axial_ref: object = None
    v_disp_chord: object = None
    inertia: float | None = None


_ZIK_SENS = ("friction", "fill", "granular_viscosity", "wall_repose_angle", "wall_decay_length")
_RAJ_SENS = ("friction", "fill", "flux_coefficient", "flux_exponent")
_LAYER_BAD = {
    "end_wall_friction": (-0.1, "valid range"),
    "rheology_coefficient": (0.0, "valid range"),
}

#: the one table: every registered model, by name
MODELS: dict[str, Entry] = {
    # Zik's tiers are covered by test_stress; its lanes here are ones the primary scheme solves
    "zik": Entry(
        "pairs",
        partner="end_wall",
        build=_build_zik_end_wall,
        sens=_ZIK_SENS,
        bad=(
            (0, {"fill": math.nan}),
            (4, {"friction": 2.0}),
            (9, {"speed": 1.1 * WC}),
            (30, {"wall_repose_angle": 95.0}),
        ),
        settings=jaxdrum.SolverSettings(fallback=False),
        lambda_ref=_zik_lambda,
        surface_ref=lambda value, lam: reference_surface(lam, value("friction"), value("fill")),
        fill_ref=lambda value, lam, d: reference_fill_at(lam, value("friction"), d),
    ),
    # Rajchenbach's surfaces need adaptive steps over most of its range (see test_models.py)
    "rajchenbach": Entry(
        "pairs",
        out_of_range={"flux_coefficient": (-0.2, "valid range"), "flux_exponent": (1.5, "(0, 1]")},
        partner="parabola",
        build=_build_rajchenbach,
        sens=_RAJ_SENS,
        bad=((0, {"flux_coefficient": 0.01}), (4, {"flux_exponent": 1.5}), (9, {"fill": math.nan})),
        settings=jaxdrum.SolverSettings(n_steps=None, rtol=1e-12, fallback=False),
        lambda_ref=_raj_lambda,
        surface_ref=lambda value, lam: reference_rajchenbach_surface(
            lam, value("friction"), value("fill"), n=value("flux_exponent")
        ),
        fill_ref=lambda value, lam, d: reference_flux_fill_at(
            None, lam, value("friction"), d, angle=rajchenbach_angle(value("friction"), value("flux_exponent"))
        ),
    ),
    "chord": Entry(
        "pairs",
        partner="parabola",
        build=_build_chord,
        sens=("friction", "fill"),
        bad=((0, {"fill": 1.5}), (4, {"friction": -1.0}), (9, {"fill": math.nan})),
        settings=jaxdrum.SolverSettings(),
        lambda_ref=lambda value: math.inf,
        surface_ref=lambda value, lam: _chord_centre(value),
        fill_ref=lambda value, lam, d: chord_fill(d),
    ),
    "flowing_layer": Entry("layer", out_of_range=_LAYER_BAD, inertia=1.0),
    "taberlet": Entry("layer", out_of_range=_LAYER_BAD, inertia=0.0),  # J = 0
    "parabola": Entry("pairs", axial_ref=_parabola_axial, v_disp_chord=_parabola_v_disp_chord),
    "end_wall": Entry(
        "pairs",
        out_of_range={"wall_repose_angle": (95.0, "90"), "wall_decay_length": (-0.1, "valid range")},
        axial_ref=_end_wall_axial,
        v_disp_chord=_end_wall_v_disp_chord,
    ),
}

#: the test file of each program, relative to tests/
PROGRAM_FILES = {"pairs": "models/test_models.py", "layer": "models/test_flowing_layer.py"}
_PAIR_FIELDS = ("partner", "build", "sens", "bad", "settings", "lambda_ref", "surface_ref", "fill_ref")


def check(azimuthal: dict, axial: dict, table: dict = MODELS) -> None:
    """Raise ``LookupError`` naming the first model the table does not catalogue as it must."""
    registered = {**{n: ("azimuthal", c) for n, c in azimuthal.items()}, **{n: ("axial", c) for n, c in axial.items()}}
    for name, (kind, cls) in registered.items():
        if name not in table:
            raise LookupError(f"{kind} model {name!r} is registered but has no entry in tests/catalogue.py MODELS")
        e = table[name]
        if e.program not in PROGRAM_FILES:
            raise LookupError(f"{name}: program {e.program!r}, not one of {', '.join(PROGRAM_FILES)}")
        if set(e.out_of_range) != set(cls.parameters):
            raise LookupError(
                f"{name}: out_of_range covers {sorted(e.out_of_range)}, its parameters are {list(cls.parameters)}"
            )
        if kind == "azimuthal" and e.program == "pairs":
            missing = [f for f in _PAIR_FIELDS if getattr(e, f) in (None, ())]
            if missing or e.partner not in axial:
                raise LookupError(
                    f"{name}: a pair entry needs {', '.join(missing or ['partner'])} (a registered axial model)"
                )
        if kind == "azimuthal" and e.program == "layer" and e.inertia is None:
            raise LookupError(f"{name}: a layer entry needs its inertia switch")
        if kind == "axial" and (e.axial_ref is None or e.v_disp_chord is None):
            raise LookupError(f"{name}: an axial entry needs axial_ref and v_disp_chord")
        if kind == "axial" and not any(table[a].partner == name for a in azimuthal if a in table):
            raise LookupError(f"axial model {name!r} is the partner of no pair program")
    for name in table:
        if name not in registered:
            raise LookupError(f"tests/catalogue.py MODELS has {name!r}, which no registry holds")


check(jaxdrum.AZIMUTHAL_MODELS, jaxdrum.AXIAL_MODELS)


def names(program: str | None = None, kind: str | None = None) -> tuple[str, ...]:
    """Registered model names (registry order), of one program and / or kind ("azimuthal", "axial")."""
    pool = {"azimuthal": AZIMUTHAL, "axial": AXIAL}.get(kind, REGISTERED)
    return tuple(n for n in pool if program is None or MODELS[n].program == program)


def pairs() -> dict[str, jaxdrum.Models]:
    """{"zik+end_wall": Models(...)}: the pair programs, one per azimuthal model of the "pairs" program."""
    return {
        f"{n}+{MODELS[n].partner}": jaxdrum.Models(
            jaxdrum.AZIMUTHAL_MODELS[n](), jaxdrum.AXIAL_MODELS[MODELS[n].partner]()
        )
        for n in names("pairs", "azimuthal")
    }


def kind_of(name: str) -> str:
    return "azimuthal" if name in AZIMUTHAL else "axial"


def parameters(exclude: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The parameters the registered models declare (each once, registry order), but those of ``exclude``."""
    out: list[str] = []
    for n in REGISTERED:
        if n not in exclude:
            cls = (jaxdrum.AZIMUTHAL_MODELS if n in AZIMUTHAL else jaxdrum.AXIAL_MODELS)[n]
            out += [f for f in cls.parameters if f not in out]
    return tuple(out)


def out_of_range_cases() -> list[tuple[str, str, float, str]]:
    """(model, parameter, refused value, text of the message) for every parameter of every model."""
    return [(n, f, v, text) for n in REGISTERED for f, (v, text) in MODELS[n].out_of_range.items()]
