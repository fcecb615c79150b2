"""An imported hand: a published model (URDF / MJCF) cut to its palm, split into fingers, with the
hand config's own sections merged over what the file has.

The import (:mod:`handpipe.model.import_urdf`, :mod:`handpipe.model.import_mjcf`) gives the
file's whole tree and, in SI, its tendons, actuators, couplings and joint springs. Here:

* the tree is re-rooted at ``model.palm`` (what is above it, a mount or a wrist with its joints,
  is left out, with a note);
* a finger is the chain of movable joints from the palm to its tip (``model.fingers``, a link or
  a site; a site becomes a frame-only tip link ``<site>`` on its body); by default one finger per
  leaf link below the palm. Every movable joint must be on exactly one finger;
* the config's ``joints``, ``couplings``, ``actuators`` and ``tendons`` replace imported entries of
  the same name (a coupling: the same follower) and add the others; ``model.drop`` removes
  imported ones. The merged lists hold the config's entries first, so that a problem in them is
  reported at its YAML line and one in an imported entry at its XML line.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from handpipe.config.hand import HandConfig
from handpipe.config.tendon import Actuator, JointProps, Tendon
from handpipe.errors import ConfigError, Issue
from handpipe.model.dh_tree import tip_inertial
from handpipe.model.imported import ImportedModel, ImportNote, with_handpipe_names, xml_issue
from handpipe.model.tree import Joint, KinematicTree, Link

Loc = tuple[Any, ...]
AddIssue = Callable[[Loc, str], None]


@dataclass(frozen=True)
class ChainSpec:
    """A finger of an imported hand: the movable joints from the palm to its tip frame.

    Attributes:
        joint_names: the chain's movable joints, palm first.
        link_names: the link each of them moves (its child), in the same order.
        tip_name: the tip frame (a link of the tree).
        joint_limits: (n, 2) [rad or m].
    """

    name: str
    joint_names: tuple[str, ...]
    link_names: tuple[str, ...]
    tip_name: str
    joint_limits: np.ndarray
    #: (n, 3) each joint's axis in its child link's frame.
    joint_axes: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)


@dataclass(frozen=True)
class ImportedHand:
    """The imported part of a hand: the file as read, the tree at the palm, the fingers."""

    model: ImportedModel
    tree: KinematicTree
    fingers: tuple[ChainSpec, ...]
    notes: tuple[ImportNote, ...]
    #: Imported entries of the merged sections, by (section, index in the merged list): their names.
    imported_names: dict[tuple[str, int], str]

    @functools.cached_property
    def movable_names(self) -> tuple[str, ...]:
        return tuple(j for f in self.fingers for j in f.joint_names)

    def fk(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Every link frame in the palm frame for the hand joint vector ``q`` (finger order)."""
        return self.tree.fk(dict(zip(self.movable_names, (float(x) for x in q))))


def _checked_inertia(link: Link, model: ImportedModel, balance: bool, notes: list[ImportNote], refused: list[Issue]) -> Link:
    """``link``, its inertia balanced (with a note) if it is not physical and ``balance``; else an issue in ``refused``."""
    from handpipe.model.tree import balanced, physical

    if link.inertial is None or physical(link.inertial):
        return link
    where = model.place("link", link.name) or model.place("body", link.name)
    w = np.sort(np.linalg.eigvalsh(link.inertial.inertia))
    if not balance:
        refused.append(xml_issue(where, f"link {link.name!r}: principal moments {w[0]:.4g}, {w[1]:.4g}, {w[2]:.4g} kg m^2 "
                                        "are no real body's (A + B < C); fix the file, or set model.balance_inertia: true", model.source))
        return link
    fixed = balanced(link.inertial)
    notes.append(ImportNote(where, f"link {link.name!r}: inertia {w[0]:.4g}, {w[1]:.4g}, {w[2]:.4g} kg m^2 (A + B < C) "
                                   f"balanced to {float(np.mean(w)):.4g} kg m^2 on each axis (model.balance_inertia)"))
    return replace(link, inertial=fixed)


def read_model(cfg: HandConfig, base_dir: Path, add: AddIssue) -> Optional[ImportedModel]:
    """Import the file ``cfg.model`` names (relative to ``base_dir``); None (and an issue at the
    YAML line) when there is no such file. Problems inside the file raise ConfigError at its lines."""
    assert cfg.model is not None
    kind = "mjcf" if cfg.model.mjcf is not None else "urdf"
    value = cfg.model.mjcf if cfg.model.mjcf is not None else cfg.model.urdf
    assert value is not None
    path = (base_dir / value).resolve()
    if not path.is_file():
        add(("model", kind), f"no such {kind.upper()} file {path}; give a path relative to the hand YAML")
        return None
    if kind == "mjcf":
        from handpipe.model.import_mjcf import import_mjcf

        return import_mjcf(path)
    from handpipe.model.import_urdf import import_urdf

    return with_handpipe_names(import_urdf(path, density=cfg.density))


def import_hand(cfg: HandConfig, base_dir: Path, add: AddIssue, ls: float, ang: float) -> Optional[tuple[HandConfig, ImportedHand]]:
    """The imported hand of ``cfg`` and ``cfg`` with the imported sections merged in (the file's
    units: ``ls`` metres and ``ang`` radians per unit); None when a problem was reported to ``add``."""
    assert cfg.model is not None
    src = cfg.model
    read = read_model(cfg, base_dir, add)
    if read is None:
        return None
    model = read
    full = model.tree
    names = set(full.link_names)
    palm = src.palm or full.root
    if palm not in names:
        add(("model", "palm"), f"no link {palm!r} in {model.source.name}; links: {', '.join(full.link_names)}")
        return None
    notes = list(model.notes)
    keep = full.subtree(palm)
    above = [j.name for j in full.joints if (j.child not in keep or j.child == palm) and j.type != "fixed"]
    if above:
        notes.append(ImportNote(None, f"above the palm {palm!r}, left out with their links: joints {', '.join(above)}"))
    joints = [j for j in full.joints if j.child in keep and j.child != palm]
    refused: list[Issue] = []
    links = [_checked_inertia(l, model, src.balance_inertia, notes, refused) for l in full.links if l.name in keep]
    if refused:
        raise ConfigError(refused)
    kept_joints = {j.name for j in joints}
    lost = sorted(set(model.joints) - kept_joints) + sorted({c.joint for c in model.couplings if c.joint not in kept_joints or c.follows not in kept_joints})
    if lost:
        notes.append(ImportNote(None, f"joint springs, damping and couplings of joints above the palm left out: {', '.join(lost)}"))
    model = replace(model, joints={n: p for n, p in model.joints.items() if n in kept_joints},
                    couplings=tuple(c for c in model.couplings if c.joint in kept_joints and c.follows in kept_joints))
    sites = [s for s in full.sites if s.link in keep]
    site_of = {s.name: s for s in sites}

    # Fingers: tips given (links or sites), or every leaf below the palm.
    tips = dict(src.fingers)
    if not tips:
        tmp = KinematicTree(palm, tuple(links), tuple(joints), (), full.name)
        tips = {leaf: leaf for leaf in tmp.leaves() if any(j.type != "fixed" for j in tmp.path(leaf))}
    fingers: list[ChainSpec] = []
    owner: dict[str, str] = {}
    for fname, tip in tips.items():
        loc = ("model", "fingers", fname)
        if tip in site_of and tip not in keep:
            s = site_of[tip]
            tip_link = tip if tip not in names else f"{tip}_site"
            links.append(Link(tip_link, tip_inertial()))
            joints.append(Joint(f"{tip_link}_joint", "fixed", s.link, tip_link, s.pose))
            tip = tip_link
        elif tip not in keep:
            where = "above the palm" if tip in names else "not a link or site of the model"
            add(loc, f"tip {tip!r} is {where}; links below {palm!r}: {', '.join(sorted(keep - {palm}))}")
            continue
        tree = KinematicTree(palm, tuple(links), tuple(joints), (), full.name)
        chain = [j for j in tree.path(tip) if j.type != "fixed"]
        shared = [j.name for j in chain if j.name in owner]
        if shared:
            add(loc, f"joints {', '.join(shared)} are also on finger {owner[shared[0]]!r}; a joint belongs to one finger")
            continue
        for j in chain:
            owner[j.name] = fname
        fingers.append(ChainSpec(
            name=fname, joint_names=tuple(j.name for j in chain), link_names=tuple(j.child for j in chain), tip_name=tip,
            joint_limits=np.array([j.limits for j in chain], dtype=float).reshape(-1, 2),
            joint_axes=np.array([j.axis for j in chain], dtype=float).reshape(-1, 3),
        ))
    stray = [j.name for j in joints if j.type != "fixed" and j.name not in owner]
    if stray and fingers:
        add(("model", "fingers"), f"joints {', '.join(stray)} are on no finger; give a finger whose tip is below them")
    if not fingers:
        add(("model", "fingers"), "the model has no finger: no movable joint below the palm")
        return None
    tree = KinematicTree(palm, tuple(links), tuple(joints), tuple(sites), full.name)

    merged, imported_names = _merge(cfg, model, ls, ang, add)
    hand = ImportedHand(model, tree, tuple(fingers), tuple(notes), imported_names)
    return merged, hand


def _merge(cfg: HandConfig, model: ImportedModel, ls: float, ang: float, add: AddIssue) -> tuple[HandConfig, dict[tuple[str, int], str]]:
    """``cfg``'s tendon sections in SI with the imported ones added (config entries first, then the
    imported ones it does not replace). Resolving it with unit scales 1 needs no conversion of the
    imported values, so that a build from ``resolved.yaml`` gives the same hand, bit for bit."""
    assert cfg.model is not None
    own = sections_si(cfg, ls, ang)
    drop = set(cfg.model.drop)
    known = {t.name for t in model.tendons} | set(model.actuators) | {c.joint for c in model.couplings}
    for i, name in enumerate(cfg.model.drop):
        if name not in known:
            add(("model", "drop", i), f"nothing imported is called {name!r}; imported tendons, actuators and coupled joints: {', '.join(sorted(known)) or '(none)'}")
    own_t = {t.name for t in cfg.tendons}
    tendons = list(own["tendons"])
    imported_names: dict[tuple[str, int], str] = {}
    for t in model.tendons:
        if t.name not in own_t and t.name not in drop:
            imported_names[("tendons", len(tendons))] = t.name
            tendons.append(t)
    actuators = dict(own["actuators"])
    for name, a in model.actuators.items():
        if name not in actuators and name not in drop:
            actuators[name] = a
    own_c = {c.joint for c in cfg.couplings}
    couplings = list(own["couplings"])
    for c in model.couplings:
        if c.joint not in own_c and c.joint not in drop:
            imported_names[("couplings", len(couplings))] = c.joint
            couplings.append(c)
    joints = dict(model.joints)
    for name, given in own["joints"].items():  # what the config gives replaces the file's, field by field
        base = joints.get(name)
        joints[name] = base.model_copy(update={f: getattr(given, f) for f in given.model_fields_set}) if base else given
    merged = cfg.model_copy(update={**own, "tendons": tuple(tendons), "actuators": actuators, "couplings": tuple(couplings), "joints": joints})
    return merged, imported_names


def sections_si(cfg: HandConfig, ls: float, ang: float) -> dict[str, Any]:
    """The tendon-related sections of ``cfg`` (tendons, actuators, couplings, joints, joint
    defaults) in m and rad, as written (nothing resolved): ``ls`` m and ``ang`` rad per unit."""
    from handpipe.model.resolve import scale_joint_props

    def joint(p: JointProps) -> JointProps:
        return scale_joint_props(p, ang)

    return {
        "tendons": tuple(tendon_scaled(t, ls, ang) for t in cfg.tendons),
        "actuators": {n: _actuator_units(a, ls) for n, a in cfg.actuators.items()},
        "couplings": tuple(c.model_copy(update={"offset": c.offset * ang}) for c in cfg.couplings),
        "joints": {n: joint(p) for n, p in cfg.joints.items()},
        "joint_defaults": joint(cfg.joint_defaults),
    }


def tendon_scaled(t: Tendon, k: float, ang: float) -> Tendon:
    """A tendon with every length times ``k`` and every angle times ``ang`` (directions unchanged)."""
    upd: dict[str, Any] = {}
    if t.path is not None:
        from handpipe.model.resolve import scale_via_point

        upd["path"] = tuple(scale_via_point(p, k) for p in t.path)
    if t.pulleys is not None:
        upd["pulleys"] = tuple(
            p.model_copy(update={"radius": p.radius * k, "wrap_angle": p.wrap_angle * ang if p.wrap_angle is not None else None})
            for p in t.pulleys
        )
    for f in ("rest_length", "free_length", "presliding"):
        if getattr(t, f) is not None:
            upd[f] = getattr(t, f) * k
    if t.sheath is not None:
        sh = t.sheath
        upd["sheath"] = sh.model_copy(update={
            "bend": sh.bend * ang if sh.bend is not None else None,
            "path": tuple(tuple(x * k for x in p) for p in sh.path) if sh.path is not None else None,
            "compliance": sh.compliance * k,
        })
    return t.model_copy(update=upd)


def _actuator_units(a: Actuator, ls: float) -> Actuator:
    return a.model_copy(update={
        "min_pull": a.min_pull * ls, "max_pull": a.max_pull * ls if a.max_pull is not None else None,
        "max_speed": a.max_speed * ls if a.max_speed is not None else None,
    })


def imported_issue(hand: ImportedHand, loc: Loc, message: str) -> Optional[Issue]:
    """An issue about an imported entry of a merged section, at its XML line (None: a config entry)."""
    if len(loc) >= 2 and isinstance(loc[1], int) and (loc[0], loc[1]) in hand.imported_names:
        name = hand.imported_names[(str(loc[0]), loc[1])]
        kind = "tendon" if loc[0] == "tendons" else "joint"
        where = hand.model.place(kind, name)
        return xml_issue(where, f"imported {kind} {name!r}: {'.'.join(str(x) for x in loc[2:]) + ': ' if loc[2:] else ''}{message}", hand.model.source)
    return None


