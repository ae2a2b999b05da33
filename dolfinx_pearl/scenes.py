"""Scenes: TOML files -> validated, typed, fully resolved parameters (a frozen Scene).

``load``/``resolve`` return a ``Scene``: one frozen dataclass per section, generated from the
schema below (the single source of truth: keys, defaults, docs, checks), read as attributes
(``scene.model.eps``, ``scene.derived.c0``); lists are tuples, ``solver.petsc`` a read-only
mapping.  ``scene.to_dict()`` / ``to_toml(scene)`` give the plain data a run records.

A scene file only states what differs from the defaults below.  Every key has a type and a
range; ``--set section.key=value`` overrides take TOML syntax (``--set model.c0=0.1``,
``--set model.area_constraint=global``, ``--set time.output_times=[1,2]``).

``model.c0`` is the Helfrich spontaneous curvature in 1/length, or a string ``"x/lambda"``
meaning x / lambda with lambda = V/A of the initial shape (r/2 for a tube, R/3 for a sphere):
the paper's figure captions quote C0 in those units.  A closed tube's own V/A is lower than r/2
(its caps): to hold a C0 lambda there, give C0 in 1/length from the measured V/A (docs/usage.md,
"The paper's scenes at fixed lambda"; results/constraints/).

This module knows nothing of dolfinx.
"""
import collections.abc
import copy
import dataclasses
import math
import os
import pathlib
import re
import tomllib
import unicodedata

from .shapes import chain_centres, chain_length

SCENE_DIR = pathlib.Path(__file__).resolve().parent / "scenes"


class SceneError(ValueError):
    """Bad scene input; the CLI prints it as one line and exits 2."""


class Key:
    """kind: float, int, bool, str, list, dict or "c0"; ``item``: the kind of a list's items."""

    def __init__(self, default, kind, check=None, doc="", choices=None, item=None):
        self.default, self.kind, self.check, self.doc, self.choices = default, kind, check, doc, choices
        self.item = item


pos = (lambda v: v > 0, "must be > 0")
nonneg = (lambda v: v >= 0, "must be >= 0")
positive_int = (lambda v: v >= 1, "must be >= 1")
unique = (lambda v: len(set(v)) == len(v), "must not repeat an item")
MAX_MODES = 1000  # initial.modes: a (nodes x modes) array is evaluated on every rank
MAX_INT = 2**31 - 1  # integers reach PETSc (max_it, ...) and C as 32-bit ints

# section -> key -> Key.  kind: float, int, bool, str, list, dict, "c0" (number or "x/lambda")
PDE_SCHEMA = {
    "scene": {
        "name": Key("custom", str, doc="scene name (output folder results/runs/<name>: no '/', "
                                       "no '..', no control characters)"),
        "description": Key("", str),
        "kind": Key("pde", str, choices=["pde", "energetics"]),
    },
    "geometry": {
        "coordinates": Key("axisymmetric", str, choices=["axisymmetric", "cartesian2d", "3d"],
                           doc="axisymmetric: the meridional half-plane (z, r), weight 2 pi r; "
                               "cartesian2d: the same meshes as a plane, weight 1 (a tube is a flat "
                               "membrane); 3d: the body in 3D, its axis the z axis (shapes tube and sphere)"),
        "symmetry": Key("quarter", str, choices=["quarter", "full"],
                        doc="3d: mesh the quarter x >= 0, y >= 0 (two mirror planes: every mode "
                            "symmetric about both) or the full body"),
        "shape": Key("tube", str, choices=["tube", "sphere", "spheres"],
                     doc="tube, sphere, or spheres: a prepared chain on the axis (radii, gap)"),
        "radius": Key(15.0, float, pos, "tube radius r0 or sphere radius R"),
        "radii": Key([], list, item=float, doc="spheres: the chain's radii along the axis"),
        "gap": Key(8.0, float, pos, "spheres: distance between neighbouring surfaces"),
        "neck": Key(0.0, float, nonneg, "spheres: > 0 joins neighbouring spheres by a neck of this "
                                        "radius (they overlap, meeting in that circle; gap unused)"),
        "length": Key(170.0, float, pos, "tube: z of the tip (base at z = 0)"),
        "cap": Key(True, bool, doc="tube: hemispherical end cap (false: open segment along the whole domain)"),
        "domain_length": Key(200.0, float, pos, "tube: domain extent in z; sphere(s): box length"),
        "domain_radius": Key(40.0, float, pos, "domain extent in r"),
        "fine_radius": Key(0.0, float, nonneg, "r extent of the fine mesh (0: 1.8 x radius)"),
        "fine_margin": Key(0.0, float, nonneg, "fine mesh beyond the tip / sphere (0: 0.5 x radius; "
                                               "spheres: 0.5 x the smallest)"),
        "fine_band": Key(0.0, float, nonneg, "spheres: fine mesh only within this distance of the "
                                             "spheres' surfaces, a band following the membrane "
                                             "(0: a box per sphere, fine_margin beyond it)"),
    },
    "mesh": {
        "h": Key(0.5, float, pos, "mesh size at the membrane"),
        "h_far": Key(2.0, float, pos, "mesh size away from it"),
        "structured": Key(False, bool, doc="uniform right-triangle mesh of size h everywhere"),
        "revolved": Key(False, bool, doc="3D: the axisymmetric half-plane mesh swept about the axis "
                                         "in angular steps of h at the membrane (prisms cut into "
                                         "tetrahedra) instead of free tetrahedra"),
        "max_memory_mb": Key(0.0, float, nonneg,
                             "refuse a mesh whose estimated run memory exceeds this "
                             "(0: this machine's physical memory); raise it to override the guard"),
    },
    "model": {
        "eps": Key(1.0, float, pos, "interface width epsilon"),
        "c0": Key(0.0, "c0", doc="Helfrich spontaneous curvature C0^(0) (1/length, or 'x/lambda')"),
        "c0_polymer": Key(0.0, float, doc="polymer-induced C0^(1) (1/length): C0 = C0^(0) + C0^(1) rho"),
        "density": Key("uniform", str, choices=["uniform", "tip", "dynamic"],
                       doc="polymer density rho: uniform (no field), decaying from the tip (a frozen "
                           "field), or dynamic (a conserved unknown on the membrane, docs/model.md)"),
        "density_value": Key(0.0, float, nonneg, "rho (uniform) or rho at the tip"),
        "density_length": Key(20.0, float, pos, "tip density: decay length along z"),
        "density_initial": Key("uniform", str, choices=["uniform", "tip"],
                               doc="dynamic: initial rho = density_value, or density_value "
                                   "exp(-|length - z| / density_length)"),
        "density_diffusion": Key(1.0, float, pos, "dynamic: surface diffusion coefficient D (length^2/time)"),
        "density_entropy": Key(1.0, float, pos, "dynamic: kT per polymer site area, the mixing "
                                                "entropy's prefactor (units of kappa / length^2)"),
        "density_source": Key("none", str, choices=["none", "tip", "global"],
                              doc="dynamic: polymer added over the source window, near the tip "
                                  "(exp(-|length - z| / density_source_length)) or everywhere"),
        "density_source_rate": Key(0.0, float, nonneg, "source: d rho/dt = rate chi(x) (1 - rho) (1/time)"),
        "density_source_start": Key(0.0, float, nonneg, "source: start of the window (time)"),
        "density_source_duration": Key(0.0, float, nonneg, "source: length of the window (time)"),
        "density_source_length": Key(10.0, float, pos, "tip source: decay length along z"),
        "mobility": Key(1.0, float, pos, "M in d phi/dt = M lap(dF_eff/dphi)"),
        "area_constraint": Key("none", str, choices=["none", "global", "local"]),
        "tension": Key(0.0, float, nonneg, "a prescribed membrane tension Sigma (kappa / length^2): F_eff "
                                           "gains Sigma x area (0: nothing built; needs area_constraint=none "
                                           "and inextensible=false)"),
        "local_rate": Key(1e-3, float, pos, "local multiplier: ascent rate beta (results/local-constraint/)"),
        "local_penalty": Key(0.0, float, nonneg, "local constraint: augmented-Lagrangian penalty c"),
        "degree": Key(1, int, positive_int, "Lagrange degree of every field"),
        "flow": Key("none", str, choices=["none", "stokes"],
                    doc="none: purely diffusive dynamics; stokes: phi advected by a Stokes flow driven "
                        "by the membrane force (velocity and pressure unknowns, docs/model.md)"),
        "viscosity": Key(1.0, float, pos, "flow: the fluid's viscosity eta (time in units of eta r0^3 / kappa)"),
        "inextensible": Key(False, bool, doc="flow: a tension field sigma(x) holds the surface divergence of "
                                             "u to zero on the diffuse membrane (local inextensibility, docs/model.md)"),
        "dilational_viscosity": Key(1e6, float, pos, "inextensible: the regularisation's membrane dilational "
                                                     "viscosity eta_d (eta x length); inextensible as eta_d / (eta R) -> inf"),
        "kT": Key(0.0, float, nonneg, "thermal noise: temperature in units of kappa (0: deterministic; "
                                      "needs time.scheme=be, time.adaptive fixed or newton; seeded by initial.seed)"),
    },
    "boundary": {
        "base": Key("closed", str, choices=["closed", "reservoir", "open"],
                    doc="tube base z=0: closed (no flux), a lipid reservoir holding the tube "
                        "profile (phi fixed, mu=0), or open (mu=0 only: lipid and volume flow "
                        "through it, the membrane meets it at a right angle, radius free)"),
        "walls": Key("free-slip", str, choices=["free-slip", "no-slip"],
                     doc="flow: every side but the axis holds u.n = 0 and no tangential stress "
                         "(free-slip, a mirror plane) or u = 0 (no-slip); the axis holds u_r = 0"),
    },
    "initial": {
        "perturbation": Key(0.0, float, nonneg, "relative amplitude of a radius perturbation"),
        "modes": Key(8, int, (lambda v: 1 <= v <= MAX_MODES, f"must lie in [1, {MAX_MODES}]"),
                     "number of random axial modes in it"),
        "seed": Key(1, int, nonneg, "seed of the perturbation (independent of MPI ranks)"),
        "relax": Key(5.0, float, nonneg,
                     "evolve the sampled tanh profile for this time, in units of eps^2/M, "
                     "before t = 0 so the interface settles into the discrete profile (0: off)"),
        "relax_mobility": Key(0.0, float, nonneg,
                              "flow: M during that relaxation, its time unit eps^2/M then this M's "
                              "(0: model.mobility); a small flow-scene M relaxes the profile while "
                              "the shape stays (the flow moves it on eta r0^3/kappa)"),
    },
    "time": {
        "t_end": Key(1.0, float, nonneg, "end time (0: report the initial state only)"),
        "dt": Key(1.0, float, pos, "first time step"),
        "dt_min": Key(1e-6, float, pos),
        "dt_max": Key(1e6, float, pos),
        "grow": Key(1.5, float, (lambda v: v >= 1, "must be >= 1"),
                    "newton: dt factor on easy steps; error: the smallest growth taken (else dt stays)"),
        "shrink": Key(0.5, float, (lambda v: 0 < v < 1, "must be in (0, 1)")),
        "grow_below_its": Key(4, int, nonneg, "grow dt when Newton needed at most this many its"),
        "shrink_above_its": Key(8, int, positive_int, "shrink dt when Newton needed at least this many"),
        "output_times": Key([], list, item=float, doc="times in [0, t_end] the stepper must hit exactly"),
        # defaults: what ran the main job fastest and with fewest rejections, measured side by
        # side (README "Measured"); bdf2 + error + jacobian_reuse = "dt" is 2.3x faster on its
        # first 10 % (results/step-cost/) but rejects more steps once the pearls form
        "scheme": Key("be", str, choices=["be", "bdf2"],
                      doc="be: backward Euler (order 1); bdf2: variable-step BDF2 (order 2, first step BE)"),
        "adaptive": Key("newton", str, choices=["newton", "error", "fixed"],
                        doc="dt from Newton iteration counts, from a local error estimate vs time.tol, or fixed"),
        "predictor": Key(True, bool, doc="start Newton from the state extrapolated from past steps (needs adaptive=error or scheme=bdf2)"),
        "energy_guard": Key(True, bool, doc="reject (and halve) a step whose energy rises (not with area_constraint=local)"),
        "tol": Key(3e-2, float, pos, "adaptive=error: local error tolerance (max norm of phi per step)"),
        "dt_levels": Key(0.0, float, (lambda v: v == 0 or v > 1, "must be 0 or > 1"),
                         "adaptive=error: dt moves on the levels dt_max / L^k, one level up at a time "
                         "(0: continuously); with jacobian_reuse = dt a factor serves many steps"),
        "max_steps": Key(0, int, nonneg, "stop after this many steps (0: no limit)"),
    },
    "solver": {
        "rtol": Key(1e-9, float, pos),
        "atol": Key(1e-10, float, pos),
        "max_it": Key(25, int, positive_int, "Newton iterations per step (a reused Jacobian converges linearly)"),
        "jacobian_reuse": Key("never", str, choices=["never", "step", "dt", "factor"],
                              doc="rebuild J every Newton iteration, once per step, or only when dt "
                                  "changes; factor: J every iteration, solved by GMRES with an "
                                  "earlier J's LU factor, renewed past reuse_max_krylov iterations"),
        "reuse_max_krylov": Key(10, int, positive_int,
                                "jacobian_reuse=factor: renew the factor when GMRES needed more"),
        "reuse_contraction": Key(0.25, float, (lambda v: 0 < v < 1, "must be in (0, 1)"),
                                 "rebuild a reused J when ||F|| falls by less than this factor"),
        "reuse_dt_ratio": Key(1.0, float, (lambda v: v >= 1, "must be >= 1"),
                              "jacobian_reuse=dt: a J built at dt_J serves dt in [dt_J/r, r dt_J] (1: equal dt only)"),
        "linear": Key("lu", str, choices=["lu", "gmres-block", "gmres-fprime", "gmres-amg"],
                      doc="Newton's linear solver: MUMPS LU; GMRES with the block preconditioner "
                          "of block_pc.py whose phi Schur model freezes f' (gmres-block: three AMG "
                          "V-cycles, dt <~ 10-100 only) or keeps f'(phi) (gmres-fprime: one AMG "
                          "V-cycle and one MUMPS LDL^T of the fourth-order phi block, options "
                          "blockpc_g_; counts grow at dt >= 1e4 on the default scene; gmres-amg: "
                          "the same with that block solved by inner GMRES over two AMG V-cycles "
                          "on L + sM, options blockpc_g_ and blockpc_l_, AMG only; fields phi, "
                          "Phi, mu with P1)"),
        "petsc": Key({}, dict, doc="PETSc options without the leading '-' (values: strings, numbers, "
                                   "true/false)"),
    },
    "output": {
        "fields": Key(["phi"], list, unique, item=str, doc="fields written to XDMF: phi, Phi, mu, sigma, a_ref, rho, velocity (flow = stokes: a P1 vector)"),
        "every": Key(1, int, positive_int, "write XDMF every N accepted steps"),
        "progress": Key(True, bool, doc="one line per step on rank 0"),
        "pearls": Key(True, bool, doc="tubes: find pearls and necks every step (history, summary, "
                                      "figures)"),
    },
    "checkpoint": {
        "every": Key(1, int, nonneg, "write checkpoint.h5 every N accepted steps (0: never by steps)"),
        "minutes": Key(0.0, float, nonneg, "also every M minutes of wall time (0: never by time)"),
    },
}

ENERGETICS_SCHEMA = {
    "scene": PDE_SCHEMA["scene"],
    "energetics": {
        "n_spheres": Key(8, int, positive_int, "spheres in the homogeneous chain"),
        "dc0_max": Key(0.5, float, pos, "largest C0 - 2/3 (units 1/lambda)"),
        "n_points": Key(201, int, (lambda v: 2 <= v <= 100000, "must lie in [2, 100000]")),
        "n_range": Key([2, 64], list, item=int, doc="range of N for C0c against N"),
    },
}

OUTPUT_FIELDS = {"phi", "Phi", "mu", "sigma", "a_ref", "rho", "velocity"}


def available():
    """{name: description} of the shipped scenes, in the order of their names (sorting the
    file names would put 'tip-pearling-3d' before 'tip-pearling': '-' < '.')."""
    out = {}
    for f in sorted(SCENE_DIR.glob("*.toml"), key=lambda f: f.stem):
        data = tomllib.loads(f.read_text())
        out[f.stem] = data.get("scene", {}).get("description", "")
    return out


def load(name_or_path, overrides=()):
    """Resolve a scene name or a TOML path plus ``KEY=VALUE`` overrides into a parameter dict."""
    path = pathlib.Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise SceneError(f"scene file '{name_or_path}' not found")
        source = str(path)
    else:
        path = SCENE_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise SceneError(f"unknown scene '{name_or_path}' (known: {', '.join(available())})")
        source = name_or_path
    try:
        text = path.read_text()
    except OSError as e:
        raise SceneError(f"cannot read scene file '{path}': {e.strerror}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"scene file '{path}' is not valid TOML: {e}") from None
    data.setdefault("scene", {}).setdefault("name", path.stem)
    for item in overrides:
        _apply_override(data, item)
    scene = resolve(data)
    return dataclasses.replace(scene, derived=dataclasses.replace(scene.derived, source=source))


def _apply_override(data, item):
    if "=" not in item:
        raise SceneError(f"--set expects KEY=VALUE, got '{item}'")
    key, raw = item.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) != 2 or not all(parts):
        raise SceneError(f"--set key '{key}' must look like section.key (e.g. model.eps)")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word: take it as a string (e.g. area_constraint=global)
    data.setdefault(parts[0], {})
    if not isinstance(data[parts[0]], dict):
        raise SceneError(f"'{parts[0]}' is not a section")
    data[parts[0]][parts[1]] = value


_KIND_WORDS = {float: "a number", int: "an integer", bool: "true or false", str: "a string",
               list: "a list", dict: "a table"}
C0_LAMBDA = re.compile(r"\s*(\S+?)\s*/\s*lambda\s*")


def _scalar(name, kind, value):
    """``value`` as ``kind`` (float, int, bool, str), or SceneError; numbers must be finite.

    Every key and every list item goes through here, so NaN, inf, a bool for a number or a
    number for a string is refused at the door whatever the key."""
    ok = isinstance(value, kind) and not (kind is not bool and isinstance(value, bool))
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok:
        raise SceneError(f"{name} must be {_KIND_WORDS[kind]}, got {value!r}")
    if kind is float:
        value = float(value)
        if not math.isfinite(value):
            raise SceneError(f"{name} must be finite, got {value!r}")
    if kind is int and abs(value) > MAX_INT:
        raise SceneError(f"{name} must lie within +-{MAX_INT} (PETSc's int), got {value!r}")
    if kind is str and any(unicodedata.category(c) == "Cc" for c in value):
        raise SceneError(f"{name} must not contain control characters, got {value!r}")
    return value


def _c0(name, value):
    """A number (1/length) or the string 'x/lambda' with x a finite number."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return _scalar(name, float, value)
    match = C0_LAMBDA.fullmatch(value) if isinstance(value, str) else None
    try:
        x = float(match.group(1)) if match else None
    except ValueError:
        x = None
    if x is None:
        raise SceneError(f"{name} must be a number (1/length) or 'x/lambda' with x a number, "
                         f"got {value!r}")
    if not math.isfinite(x):
        raise SceneError(f"{name} must be finite, got {value!r}")
    return value


def _petsc_table(name, value):
    """[solver.petsc]: option names without the dash, scalar values (a nested table or a list
    is no PETSc option value)."""
    for k, v in value.items():
        if not k or k.startswith("-") or any(c.isspace() for c in k):
            raise SceneError(f"{name}: option name {k!r} must be non-empty, without the leading "
                             "'-' and without spaces")
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            _scalar(f"{name}.{k}", float, v)
        elif not isinstance(v, (str, bool)):
            raise SceneError(f"{name}.{k} must be a string, a number or true/false, got {v!r}")
        else:
            _scalar(f"{name}.{k}", type(v), v)
    return value


def check_scene_name(name):
    """A name is a folder under results/runs/: it must not escape it or hide."""
    if not name.strip() or name in (".", "..") or "/" in name or "\\" in name or name.startswith("."):
        raise SceneError(f"scene.name must be a plain folder name (not empty, no '/' or '\\', "
                         f"not starting with '.'), got {name!r}")
    return name


def _typed(name, key, value):
    kind = key.kind
    if kind == "c0":
        value = _c0(name, value)
    elif kind is list:
        if not isinstance(value, list):
            raise SceneError(f"{name} must be a list, got {value!r}")
        if key.item is not None:
            value = [_scalar(f"{name}[{i}]", key.item, v) for i, v in enumerate(value)]
    elif kind is dict:  # the one table key: solver.petsc
        if not isinstance(value, dict):
            raise SceneError(f"{name} must be a table, got {value!r}")
        value = _petsc_table(name, value)
    else:
        value = _scalar(name, kind, value)
    if key.choices and value not in key.choices:
        raise SceneError(f"{name} must be one of {', '.join(key.choices)}; got {value!r}")
    if key.check and not key.check[0](value):
        raise SceneError(f"{name} {key.check[1]}, got {value!r}")
    return value


def resolve(data):
    """Validate a scene's raw TOML data (a dict of tables) into a frozen ``Scene``."""
    kind = data.get("scene", {}).get("kind", "pde")
    schema = ENERGETICS_SCHEMA if kind == "energetics" else PDE_SCHEMA
    data = {k: v for k, v in data.items() if k != "derived"}
    for section, values in data.items():
        if section not in schema:
            raise SceneError(f"unknown section '{section}' (known: {', '.join(schema)})")
        if not isinstance(values, dict):
            raise SceneError(f"'{section}' must be a table")
        for k in values:
            if k not in schema[section]:
                raise SceneError(f"unknown key '{section}.{k}' (known in [{section}]: "
                                 f"{', '.join(schema[section])})")
    sections = {}
    for section, keys in schema.items():
        given = data.get(section, {})
        values = {k: _typed(f"{section}.{k}", key, given[k]) if k in given
                  else copy.deepcopy(key.default) for k, key in keys.items()}
        sections[section] = SECTION_TYPES[section](**{k: _frozen(v) for k, v in values.items()})
    check_scene_name(sections["scene"].name)
    if kind == "pde":
        g = sections["geometry"]
        # 0 means "from the radius"
        size = min(g.radii) if g.shape == "spheres" and g.radii and min(g.radii) > 0 else g.radius
        sections["geometry"] = g = dataclasses.replace(
            g, fine_radius=g.fine_radius or 1.8 * g.radius, fine_margin=g.fine_margin or 0.5 * size)
        _check_chain(g)
        scene = PdeScene(**sections, derived=_derived(g, sections["model"]))
        _check_pde(scene)
    else:
        scene = EnergeticsScene(**sections, derived=Derived())
        n_range = scene.energetics.n_range
        if (len(n_range) != 2 or not all(isinstance(v, int) for v in n_range)
                or not 2 <= n_range[0] < n_range[1]):
            raise SceneError("energetics.n_range must be [N_min, N_max] with 2 <= N_min < N_max")
    return scene


def _derived(g, m):
    """lambda = V/A of the initial shape and C0 in 1/length and in units of 1/lambda:
    recomputed on every load, ignored when read back from a file."""
    if g.shape == "spheres":  # V/A = sum R^3 / (3 sum R^2)
        lam = sum(R ** 3 for R in g.radii) / (3.0 * sum(R ** 2 for R in g.radii))
    else:
        lam = g.radius / 2.0 if g.shape == "tube" else g.radius / 3.0
    c0_lambda = float(m.c0.split("/")[0]) if isinstance(m.c0, str) else m.c0 * lam
    return Derived(lambda_=lam, c0=c0_lambda / lam if isinstance(m.c0, str) else m.c0,
                   c0_lambda=c0_lambda)


def _check_chain(g):
    """geometry.radii belongs to shape = spheres, which needs it."""
    if g.shape != "spheres":
        if g.radii:
            raise SceneError(f"geometry.radii is for geometry.shape=spheres (shape is {g.shape})")
        if g.fine_band:
            raise SceneError(f"geometry.fine_band is for geometry.shape=spheres (shape is {g.shape})")
        if g.neck:
            raise SceneError(f"geometry.neck is for geometry.shape=spheres (shape is {g.shape})")
        return
    if not g.radii:
        raise SceneError("geometry.shape=spheres needs geometry.radii (e.g. [10, 10])")
    bad = [R for R in g.radii if R <= 0]
    if bad:
        raise SceneError(f"geometry.radii must all be > 0, got {bad[0]:g}")
    if g.neck and g.neck >= min(g.radii):
        raise SceneError(f"geometry.neck={g.neck:g} must be below the smallest radius {min(g.radii):g}")


def _check_pde(p):
    g, m, t, h = p.geometry, p.model, p.time, p.mesh
    eps = m.eps
    # the interface (a few eps wide) must fit inside the domain
    room = 3.0 * eps
    if g.shape == "tube":
        if g.radius + room > g.domain_radius:
            raise SceneError(f"geometry.radius={g.radius:g} does not fit: radius + 3 eps must be "
                             f"<= geometry.domain_radius={g.domain_radius:g}")
        if g.cap and not (g.radius < g.length <= g.domain_length - room):
            raise SceneError(f"geometry.length={g.length:g} must lie in (radius, domain_length - 3 eps]")
    elif g.shape == "spheres":
        extent = chain_length(g.radii, g.gap, g.neck)
        if max(g.radii) + room > g.domain_radius or extent / 2 + room > g.domain_length / 2:
            raise SceneError(f"geometry.radii do not fit: the chain ({extent:g} long, radius "
                             f"{max(g.radii):g}) + 3 eps must lie within domain_length and domain_radius")
        if not g.neck and g.gap < 2 * room:
            raise SceneError(f"geometry.gap={g.gap:g} must be >= 6 eps: neighbouring interfaces "
                             "must not overlap")
    else:
        if g.radius + room > min(g.domain_radius, g.domain_length / 2):
            raise SceneError(f"geometry.radius={g.radius:g} does not fit: radius + 3 eps must be "
                             f"<= domain_radius and <= domain_length/2")
    _check_3d(p)
    if g.shape != "tube":
        if p.boundary.base != "closed":
            raise SceneError(f"boundary.base={p.boundary.base} needs geometry.shape=tube")
    if h.h > h.h_far:
        raise SceneError(f"mesh.h={h.h:g} must be <= mesh.h_far={h.h_far:g}")
    if not t.dt_min <= t.dt <= t.dt_max:
        raise SceneError(f"time.dt={t.dt:g} must lie in [dt_min={t.dt_min:g}, dt_max={t.dt_max:g}]")
    if t.grow_below_its >= t.shrink_above_its:
        raise SceneError("time.grow_below_its must be < time.shrink_above_its")
    if t.dt_levels and t.adaptive != "error":
        raise SceneError("time.dt_levels needs time.adaptive=error")
    if p.solver.jacobian_reuse == "factor" and (p.solver.linear != "lu" or m.area_constraint == "global"):
        raise SceneError("solver.jacobian_reuse=factor needs solver.linear=lu and model.area_constraint "
                         "none or local (the bordered global system keeps its own inner solve)")
    outside = [v for v in t.output_times if not 0.0 <= v <= t.t_end]
    if outside:
        raise SceneError(f"time.output_times must lie in [0, time.t_end={t.t_end:g}], got "
                         f"{', '.join(f'{v:g}' for v in outside)}")
    fields = p.output.fields
    bad = set(fields) - OUTPUT_FIELDS
    if bad:
        raise SceneError(f"output.fields: unknown field(s) {', '.join(sorted(bad))} "
                         f"(known: {', '.join(sorted(OUTPUT_FIELDS))})")
    for name in ("sigma", "a_ref"):
        if name in fields and m.area_constraint != "local":
            raise SceneError(f"output.fields: '{name}' is a field only with model.area_constraint=local")
    if p.solver.linear != "lu" and (m.area_constraint == "local" or m.degree != 1):
        raise SceneError(f"solver.linear={p.solver.linear} needs model.degree=1 and model.area_constraint "
                         "none or global (not local)")
    if m.kT > 0 and (t.scheme != "be" or t.adaptive == "error" or m.degree != 1):
        raise SceneError("model.kT > 0 needs time.scheme=be, time.adaptive fixed or newton and "
                         "model.degree=1 (the noise's fluctuation-dissipation balance is backward "
                         "Euler's with P1; an error estimate would reject steps for the noise itself)")
    if "rho" in fields and m.density == "uniform":
        raise SceneError("output.fields: 'rho' is a field only with model.density=tip or dynamic")
    if "velocity" in fields and m.flow != "stokes":
        raise SceneError("output.fields: 'velocity' is a field only with model.flow=stokes")
    _check_density(p)
    _check_flow(p)
    check_mesh(p)


def _check_flow(p):
    m = p.model
    if m.tension and (m.area_constraint != "none" or m.inextensible):
        raise SceneError("model.tension prescribes the tension: it needs model.area_constraint=none and "
                         "model.inextensible=false (a multiplier would only shift by it)")
    if m.flow == "none":
        if m.inextensible:
            raise SceneError("model.inextensible=true needs model.flow=stokes (the tension acts through the flow)")
        if p.initial.relax_mobility:
            raise SceneError("initial.relax_mobility needs model.flow=stokes (without flow the relaxation, "
                             "timed in eps^2/M, is the same at any M)")
        return
    if p.geometry.coordinates == "3d" or p.solver.linear != "lu" or m.kT > 0:
        raise SceneError("model.flow=stokes needs 2D coordinates (axisymmetric or cartesian2d), "
                         "solver.linear=lu and model.kT=0")
    if m.inextensible and m.area_constraint != "none":
        raise SceneError(f"model.inextensible=true holds the area itself: it needs model.area_constraint=none "
                         f"(got {m.area_constraint})")


def _check_density(p):
    m = p.model
    if m.density != "dynamic":
        return
    if not 0.0 < m.density_value < 1.0:
        raise SceneError(f"model.density_value={m.density_value:g} must lie in (0, 1) with "
                         "model.density=dynamic (rho is a site fraction: its entropy has ln rho, ln(1 - rho))")
    if p.solver.linear != "lu":
        raise SceneError(f"solver.linear={p.solver.linear} needs model.density uniform or tip (not dynamic)")
    if m.density_source != "none" and (m.density_source_rate <= 0 or m.density_source_duration <= 0):
        raise SceneError("model.density_source needs density_source_rate > 0 and density_source_duration > 0")


def _check_3d(p):
    """What the 3D coordinates do not build."""
    g = p.geometry
    if g.coordinates != "3d":
        if p.mesh.revolved:
            raise SceneError("mesh.revolved=true sweeps the half-plane mesh into 3D: it needs "
                             "geometry.coordinates=3d")
        return
    if g.shape not in ("tube", "sphere"):
        raise SceneError(f"geometry.coordinates=3d builds shapes tube and sphere, not {g.shape}")
    if p.mesh.structured and not p.mesh.revolved:
        raise SceneError("mesh.structured=true is a 2D mesh; geometry.coordinates=3d meshes free "
                         "tetrahedra (mesh.revolved=true sweeps the structured half-plane)")


# -- mesh sizes that cannot work, found before gmsh runs ---------------------------------------
# The interface (tanh over ~2 sqrt2 eps) must be resolved where the membrane starts: h <= 2 eps,
# the coarsest set-up studied (results/stability/, case eps-h-0.5, completed).  Memory: the
# node count from the areas of the fine box, its ramp and the rest (gmsh's Frontal-Delaunay
# triangles of size s have 2/sqrt3 nodes per s^2), times the unknowns per node, times the
# memory per unknown.  Measured (tip-pearling, serial, peak RSS with MUMPS LU): 21 501 unknowns
# 219 MB, 73 611: 367 MB, 151 665: 619 MB, i.e. ~150 MB + 3 kB per unknown, growing slowly
# with the LU fill; the guard takes twice that per unknown.
MAX_H_OVER_EPS = 2.0
NODES_PER_H2 = 2.0 / math.sqrt(3.0)
NODES_PER_H3 = 1.2  # gmsh's tetrahedra of size s, boundary layers included: 1.0-1.4 measured (tests/test_3d.py)
MB_PER_UNKNOWN = 0.006
# 3D: MUMPS LU of 80 700 P1 unknowns on tetrahedra took 1.2 GB (issue 15): ~15 kB per unknown
MB_PER_UNKNOWN_3D = 0.03
MB_PER_RANK = 150.0     # python + dolfinx + PETSc before any mesh


def estimate_nodes(p):
    """Mesh vertices gmsh will make for the scene (no gmsh needed; within a factor ~1.3)."""
    g, m = p.geometry, p.mesh
    if g.coordinates == "3d" and m.revolved:  # every plane of the sweep holds the half-plane mesh
        planes = revolved_layers(g, m.h) + (g.symmetry == "quarter")
        return planes * estimate_nodes(dataclasses.replace(p, geometry=dataclasses.replace(
            g, coordinates="axisymmetric")))
    h, h_far = m.h, m.h_far
    if g.shape == "tube":
        z_lo, z_hi, r_max = 0.0, g.domain_length, g.domain_radius
        boxes = [(-1.0, min(g.domain_length, g.length + g.fine_margin), min(g.fine_radius, r_max))]
    else:
        half = g.domain_length / 2.0
        z_lo, z_hi, r_max = -half, half, g.domain_radius
        if g.shape == "spheres":  # domains.spheres: a box around each sphere
            boxes = [(z - R - g.fine_margin, z + R + g.fine_margin, R + g.fine_margin)
                     for z, R in zip(chain_centres(g.radii, g.gap, g.neck), g.radii)]
        else:
            w = g.radius + g.fine_margin
            boxes = [(-w, w, w)]
    if m.structured:
        return (round((z_hi - z_lo) / h) + 1) * (round(r_max / h) + 1)
    if g.shape == "spheres" and g.fine_band:
        return _estimate_nodes_band(g, h, h_far, (z_hi - z_lo) * r_max)
    if g.coordinates == "3d":
        return _estimate_nodes_3d(p, z_lo, z_hi, r_max, boxes[0])

    def clipped_area(grow):  # overlaps of neighbouring boxes counted twice: an upper estimate
        return sum(max(0.0, min(z_hi, b[1] + grow) - max(z_lo, b[0] - grow))
                   * max(0.0, min(r_max, b[2] + grow)) for b in boxes)
    ramp = 4.0 * h_far  # domains.py: the Box field's Thickness
    fine, with_ramp = clipped_area(0.0), min(clipped_area(ramp), (z_hi - z_lo) * r_max)
    far = (z_hi - z_lo) * r_max - with_ramp
    # across the ramp s grows linearly from h to h_far: the mean of 1/s^2 is 1/(h h_far)
    return NODES_PER_H2 * (fine / h**2 + (with_ramp - fine) / (h * h_far) + far / h_far**2)


def revolved_layers(g, h):
    """The angular steps of a revolved 3D mesh (``mesh.revolved``): an arc of h at the membrane's
    radius (the tube's, the sphere's), over the quarter or the whole turn."""
    turn = 0.5 * math.pi if g.symmetry == "quarter" else 2.0 * math.pi
    return max(2, math.ceil(turn * g.radius / h - 1e-9))


def _estimate_nodes_band(g, h, h_far, total):
    """domains.spheres with fine_band = w: in the half-plane each sphere's band |d| <= w is the
    half annulus of area 2 pi R w (clipped at the centre), the ramp beyond it 4 h_far wide either
    side (mean 1/s^2 = 1/(h h_far))."""
    w, ramp = g.fine_band, 4.0 * h_far

    def half_annulus(inner, outer):
        return 0.5 * math.pi * (outer ** 2 - max(0.0, inner) ** 2)
    fine = sum(half_annulus(R - w, R + w) for R in g.radii)
    with_ramp = min(total, sum(half_annulus(R - w - ramp, R + w + ramp) for R in g.radii))
    return NODES_PER_H2 * (fine / h ** 2 + (with_ramp - fine) / (h * h_far) + (total - with_ramp) / h_far ** 2)


def _estimate_nodes_3d(p, z_lo, z_hi, r_max, box):
    """The 3D mesh's vertices (domains.tube_3d / sphere_3d: a cylinder, fine in the cylinder r <=
    box[2] over box[0] <= z <= box[1] for a tube, in the ball of radius box[2] for a sphere)."""
    g, h, h_far = p.geometry, p.mesh.h, p.mesh.h_far
    ball = g.shape == "sphere"

    def clipped_volume(grow):
        r = min(r_max, box[2] + grow)
        if ball:
            return min(4.0 / 3.0 * math.pi * r ** 3, math.pi * r_max ** 2 * (z_hi - z_lo))
        return math.pi * r ** 2 * max(0.0, min(z_hi, box[1] + grow) - max(z_lo, box[0] - grow))
    total = math.pi * r_max ** 2 * (z_hi - z_lo)
    fine, with_ramp = clipped_volume(0.0), min(clipped_volume(4.0 * h_far), total)
    # across the ramp s grows linearly from h to h_far: the mean of 1/s^3 is (h + H)/(2 h^2 H^2)
    ramp_density = (h + h_far) / (2.0 * h ** 2 * h_far ** 2)
    nodes = NODES_PER_H3 * (fine / h ** 3 + (with_ramp - fine) * ramp_density
                            + (total - with_ramp) / h_far ** 3)
    return nodes / 4.0 if g.symmetry == "quarter" else nodes


def estimate_unknowns(p, nodes):
    """Unknowns of the mixed system: phi, Phi, mu (+ sigma, a_ref; + rho, nu) with P_k: ~k^2 dofs per
    vertex (+ the flow's velocity, gdim = 2 components of P_k+1, and pressure P_k)."""
    fields = 3 + 2 * (p.model.area_constraint == "local") + 2 * (p.model.density == "dynamic")
    flow = (2 * (p.model.degree + 1) ** 2 + p.model.degree ** 2) if p.model.flow == "stokes" else 0
    fields += p.model.inextensible  # the tension
    return fields * nodes * p.model.degree ** 2 + flow * nodes


def machine_memory_mb():
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20
    except (ValueError, OSError, AttributeError):
        return math.inf  # unknown: no guard


def check_mesh(p):
    g, m, eps = p.geometry, p.mesh, p.model.eps
    h_max = MAX_H_OVER_EPS * eps
    # the mesh size where the initial membrane (and eps of its interface either side) lies
    if g.shape == "tube":
        covered = g.fine_radius >= g.radius + eps and (
            not g.cap or g.length + g.fine_margin >= min(g.length + eps, g.domain_length))
    else:
        covered = (g.fine_band or g.fine_margin) >= eps
    h_membrane = m.h if covered or m.structured else max(m.h, m.h_far)
    if h_membrane > h_max:
        where = "" if h_membrane == m.h else (
            " at the membrane (geometry.fine_radius / fine_margin / fine_band leave it outside the fine mesh)")
        raise SceneError(f"{'mesh.h' if not where else 'mesh.h_far'}={h_membrane:g}{where} cannot "
                         f"resolve the membrane: the interface needs h <= {MAX_H_OVER_EPS:g} eps = "
                         f"{h_max:g} (model.eps={eps:g})")
    nodes = estimate_nodes(p)
    unknowns = estimate_unknowns(p, nodes)
    per_unknown = MB_PER_UNKNOWN_3D if g.coordinates == "3d" else MB_PER_UNKNOWN
    need_mb = MB_PER_RANK + per_unknown * unknowns
    limit_mb = m.max_memory_mb or machine_memory_mb()
    if need_mb > limit_mb:
        raise SceneError(f"mesh.h={m.h:g}, mesh.h_far={m.h_far:g}: ~{nodes:.3g} mesh nodes, "
                         f"{unknowns:.3g} unknowns need ~{need_mb:.3g} MB, more than "
                         + (f"mesh.max_memory_mb={limit_mb:g}" if m.max_memory_mb
                            else f"this machine's {limit_mb:.0f} MB")
                         + " (coarser h, or raise mesh.max_memory_mb to override)")


def to_toml(scene):
    """The resolved parameters as TOML (what ``show`` prints and what a run records)."""
    lines = []
    for section, values in scene.to_dict().items():
        lines.append(f"[{section}]")
        for k, v in values.items():
            if isinstance(v, dict):
                continue
            lines.append(f"{k} = {toml_value(v)}")
        for k, v in values.items():
            if isinstance(v, dict):
                lines.append(f"[{section}.{k}]")
                lines.extend(f"{kk} = {toml_value(vv)}" for kk, vv in v.items())
        lines.append("")
    return "\n".join(lines)


def toml_value(v):
    """A Python value in TOML syntax (what `--set` takes, what `show` prints)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    return str(v)


# -- the typed, frozen scene: one dataclass per schema section, generated from the schema ----
class Table(collections.abc.Mapping):
    """A read-only TOML table ([solver.petsc]); unlike a mappingproxy it pickles."""

    def __init__(self, items):
        self._items = dict(items)

    def __getitem__(self, key):
        return self._items[key]

    def __iter__(self):
        return iter(self._items)

    def __len__(self):
        return len(self._items)

    def __hash__(self):
        return hash(tuple(self._items.items()))

    def __repr__(self):
        return f"Table({self._items!r})"


_FIELD_TYPES = {float: float, int: int, bool: bool, str: str, "c0": float | str,
                list: tuple, dict: Table}


def _frozen(value):
    """A validated value made immutable: lists -> tuples, tables -> read-only mappings."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        return Table({k: _frozen(v) for k, v in value.items()})
    return value


def _plain(value):
    """The inverse of _frozen: the plain TOML/JSON data of a value."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Table):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _section_to_dict(self):
    return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


def _public(cls):
    """Module-level name, so the generated classes pickle (mpi4py bcast) like written ones."""
    cls.__module__ = __name__
    globals()[cls.__name__] = cls
    return cls


def _section_class(section, keys):
    fields = [(k, _FIELD_TYPES[key.kind],
               dataclasses.field(default_factory=lambda d=key.default: _frozen(copy.deepcopy(d)),
                                 metadata={"doc": key.doc}))
              for k, key in keys.items()]
    name = "".join(w.capitalize() for w in section.split("_")) + "Params"
    return _public(dataclasses.make_dataclass(
        name, fields, frozen=True, namespace={"to_dict": _section_to_dict,
                                              "__doc__": f"[{section}] of a resolved scene."}))


SECTION_TYPES = {section: _section_class(section, keys)
                 for schema in (PDE_SCHEMA, ENERGETICS_SCHEMA) for section, keys in schema.items()}


@dataclasses.dataclass(frozen=True)
class Derived:
    """Values computed from the scene (pde: lambda, C0; ``source``: what load() read)."""
    lambda_: float | None = None   # "lambda" in to_dict(): V/A of the initial shape
    c0: float | None = None        # Helfrich C0^(0) in 1/length
    c0_lambda: float | None = None  # C0^(0) lambda
    source: str | None = None      # the scene name or TOML path given to load()

    def to_dict(self):
        return {f.name.rstrip("_"): getattr(self, f.name) for f in dataclasses.fields(self)
                if getattr(self, f.name) is not None}


def _scene_to_dict(self):
    out = {f.name: getattr(self, f.name).to_dict() for f in dataclasses.fields(self)}
    if not out["derived"]:  # energetics resolved without load(): nothing derived
        del out["derived"]
    return out


def _scene_class(name, schema):
    fields = [(section, SECTION_TYPES[section]) for section in schema] + [("derived", Derived)]
    return _public(dataclasses.make_dataclass(
        name, fields, frozen=True, namespace={
            "to_dict": _scene_to_dict, "to_toml": to_toml,
            "__doc__": "A resolved scene: sections as attributes (scene.model.eps)."}))


PdeScene = _scene_class("PdeScene", PDE_SCHEMA)
EnergeticsScene = _scene_class("EnergeticsScene", ENERGETICS_SCHEMA)
