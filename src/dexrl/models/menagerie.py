"""Menagerie hands: Shadow, Allegro and LEAP loaded from MuJoCo Menagerie (registered on import).

Each hand is registered in :mod:`dexrl.models.hands` under its Menagerie folder name
(``shadow_hand``, ``wonik_allegro``, ``leap_hand``, each ``right_hand.xml``). Registering reads
no file: the model is looked up, parsed and measured when ``hands.get(name)`` first asks for it.

The model files are found (:mod:`dexrl.models.menagerie_files`) under ``$MENAGERIE_ROOT``
when it is set, else through the ``mujoco-menagerie`` package; neither:
:class:`MenagerieNotFoundError` (a ``FileNotFoundError``) says how to fix it. The sites below
are measured by :mod:`dexrl.models.menagerie_measure`.

What a Menagerie hand's HandSpec holds (names are the model's own, prefixes such as Shadow's
``rh_`` kept):

- ``joints``: every hinge joint in model order, Shadow's two wrist joints included;
  ``finger_joints`` maps each finger to the joints in its subtree, and joints in no finger
  (Shadow's wrist) to ``"wrist"``.
- ``doa_per_finger``: actuators counted by the finger of the joint they drive (for a tendon
  actuator, the tendon's first joint); wrist actuators under ``"wrist"``; Shadow's little
  metacarpal (``rh_LFJ5``) under ``"palm"``, as in the procedural hands.
- ``couplings``: ``(follower, driver, coef)`` from fixed tendons driven by an actuator (the
  first joint of the tendon is the driver, ``coef = c_follower / c_driver``) and from joint
  equalities. A Shadow tendon actuator sets the *sum* FFJ2 + FFJ1, so the coupling is
  under-actuated rather than exact.
- ``fingertips``: ``<finger>_tip`` sites added to each distal link at the end of its
  collision geoms (no model ships fingertip sites).
- a ``palm`` site added to the palm body with the shared palm frame (x transverse
  little → thumb, y wrist → fingers, z palm normal out of the grasping side), at the centre of
  the palm's collision geoms, on their grasping-side surface.
- ``finger_bases``: each finger's first link in the palm frame (for Shadow's little finger,
  its knuckle, since the metacarpal is a palm DoA: the same choice as the procedural hands).
- ``palm_extent``: (width, length) of the palm's collision geoms in the palm frame.

``HandSpec.builder`` returns a fresh ``mujoco.MjSpec`` parsed from the XML with those sites
added. Mesh paths resolve against the XML's folder, so the spec compiles from any working
directory and can be attached into a scene with
``scene.attach(hand.mjspec(), frame=scene.worldbody.add_frame(...), prefix="")`` (names stay
unchanged). The hand's ``<option>`` (e.g. Shadow's elliptic cones) is not carried by
``attach``; the scene sets its own.
"""

from __future__ import annotations

from collections.abc import Callable

import mujoco
import numpy as np

from dexrl.models import hands
from dexrl.models.menagerie_files import (
    MODELS,
    MenagerieNotFoundError,
    available,
    menagerie_root,
    model_xml,
)
from dexrl.models.menagerie_measure import (
    TIP_SITE,
    _ancestors,
    _body_id,
    _build,
    _compiled,
    _name,
    _palm_site,
    _subtree,
    _tip_site,
)

__all__ = [
    "MODELS",
    "TIP_SITE",
    "MenagerieNotFoundError",
    "available",
    "load",
    "menagerie_root",
    "model_xml",
]


def load(name: str) -> hands.HandSpec:
    """Build hand ``name``'s HandSpec from its Menagerie XML (uncached; ``hands.get`` caches)."""
    if name not in MODELS:
        raise KeyError(f"unknown Menagerie hand '{name}'; known: {', '.join(MODELS)}")
    m = MODELS[name]
    xml = model_xml(name)
    model, data = _compiled(mujoco.MjSpec.from_file(str(xml)))
    J = mujoco.mjtObj.mjOBJ_JOINT

    hinges = [j for j in range(model.njnt) if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE]
    joints = tuple(_name(model, J, j) for j in hinges)
    finger_of: dict[int, str] = {}
    for finger, root in m.fingers.items():
        bodies = set(_subtree(model, _body_id(model, root)))
        for j in hinges:
            if model.jnt_bodyid[j] in bodies:
                finger_of[j] = finger
    fingers = tuple(f for f in hands.FINGERS if f in m.fingers)
    finger_joints = {
        f: tuple(_name(model, J, j) for j in hinges if finger_of.get(j) == f) for f in fingers
    }
    wrist = tuple(_name(model, J, j) for j in hinges if j not in finger_of)
    if wrist:
        finger_joints["wrist"] = wrist

    # actuators, the joint each one drives, couplings
    actuators: list[str] = []
    doa: dict[str, int] = {f: 0 for f in fingers}
    couplings: list[tuple[str, str, float]] = []
    for a in range(model.nu):
        actuators.append(_name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, a))
        trn, target = model.actuator_trntype[a], int(model.actuator_trnid[a, 0])
        if trn == mujoco.mjtTrn.mjTRN_JOINT:
            driver = target
        elif trn == mujoco.mjtTrn.mjTRN_TENDON:
            adr, num = model.tendon_adr[target], model.tendon_num[target]
            members = [
                (int(model.wrap_objid[w]), float(model.wrap_prm[w]))
                for w in range(adr, adr + num)
                if model.wrap_type[w] == mujoco.mjtWrap.mjWRAP_JOINT
            ]
            if not members:
                raise ValueError(f"{name}: actuator {actuators[-1]} drives a tendon with no joint")
            driver, c0 = members[0]
            for j, c in members[1:]:
                couplings.append((_name(model, J, j), _name(model, J, driver), c / c0))
        else:
            raise ValueError(
                f"{name}: actuator {actuators[-1]} drives neither a joint nor a tendon"
            )
        jname = _name(model, J, driver)
        group = "palm" if jname in m.palm_joints else finger_of.get(driver, "wrist")
        doa[group] = doa.get(group, 0) + 1
    for e in range(model.neq):  # joint equalities: q1 = c0 + c1 q2 + ...
        if model.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT and model.eq_obj2id[e] >= 0:
            couplings.append(
                (
                    _name(model, J, int(model.eq_obj1id[e])),
                    _name(model, J, int(model.eq_obj2id[e])),
                    float(model.eq_data[e, 1]),
                )
            )

    joint_limits = {
        _name(model, J, j): (
            (float(model.jnt_range[j, 0]), float(model.jnt_range[j, 1]))
            if model.jnt_limited[j]
            else (-np.inf, np.inf)
        )
        for j in hinges
    }

    # sites: palm frame and fingertips (distal joint = the finger's deepest joint)
    palm_site, extent = _palm_site(m, model)
    sites = [palm_site]
    fingertips: dict[str, str] = {}
    for f in fingers:
        js = [j for j in hinges if finger_of.get(j) == f]
        distal = max(js, key=lambda j: (len(_ancestors(model, model.jnt_bodyid[j])), j))
        tip = _tip_site(model, data, f, distal)
        sites.append(tip)
        fingertips[f] = tip.name
    sites_t = tuple(sites)

    def builder() -> mujoco.MjSpec:
        return _build(xml, sites_t)

    # finger bases in the palm frame, measured on the finished hand
    model2, data2 = _compiled(builder())
    sid = mujoco.mj_name2id(model2, mujoco.mjtObj.mjOBJ_SITE, hands.PALM_SITE)
    p0, r0 = data2.site_xpos[sid], data2.site_xmat[sid].reshape(3, 3)
    bases = {}
    for f in fingers:
        b = _body_id(model2, m.bases.get(f, m.fingers[f]))
        bases[f] = tuple(float(v) for v in r0.T @ (data2.xpos[b] - p0))

    return hands.HandSpec(
        name=name,
        source="menagerie",
        fingers=fingers,
        joints=joints,
        finger_joints=finger_joints,
        actuators=tuple(actuators),
        doa_per_finger=doa,
        couplings=tuple(couplings),
        fingertips=fingertips,
        joint_limits=joint_limits,
        palm_site=hands.PALM_SITE,
        finger_bases=bases,
        palm_extent=extent,
        builder=builder,
    )


def _factory(name: str) -> Callable[[], hands.HandSpec]:
    return lambda: load(name)


for _name_ in MODELS:
    hands.register(_name_, _factory(_name_), overwrite=True)
