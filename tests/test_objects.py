"""The procedural object set (dexrl.models.objects, docs/objects.md)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
import trimesh
from mujoco.batch import Batch
from scipy.spatial.transform import Rotation

from dexrl.cli import main
from dexrl.models import objects as obj


@pytest.fixture(scope="module")
def shapes() -> tuple[obj.ObjectShape, ...]:
    return obj.object_set()


def _quat_mat(q: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=np.float64))
    return mat.reshape(3, 3)


# ---------------------------------------------------------------------------- the set


def test_counts_names_and_kinds(shapes):
    assert len(obj.objects("train")) == 60
    assert len(obj.objects("held-out")) == 20
    assert [s.name for s in obj.objects("symmetric")] == [
        "sym-cube",
        "sym-cylinder",
        "sym-sphere",
        "sym-square-prism",
    ]
    assert obj.objects("all") == shapes and len(shapes) == 84
    names = [s.name for s in shapes]
    assert len(set(names)) == len(names)
    for s in shapes:
        assert s.kind == ("primitive" if s.split == "symmetric" else s.name.split("-")[0])
        assert (len(s.parts) == 1) == (s.kind != "compound")
    train_kinds = [s.kind for s in obj.objects("train")]
    assert train_kinds.count("convex") == train_kinds.count("compound") == 30


def test_deterministic_by_seed(shapes):
    again = obj._object_set.__wrapped__(0, 6, 2, *obj.SIZE_RANGE)  # uncached
    small = obj.object_set(0, 6, 2)
    assert again == small
    assert small[:6] == shapes[:6]  # shape i depends on (seed, i) only
    other = obj.object_set(1, 6, 2)
    assert not np.allclose(other[0].parts[0].vertices[:3], small[0].parts[0].vertices[:3])
    assert obj.get("compound-003") is shapes[3]


def test_parts_convex_watertight_and_sized(shapes):
    lo, hi = obj.SIZE_RANGE
    for s in shapes:
        assert 1 <= len(s.parts) <= obj.MAX_PARTS
        for p in s.parts:
            mesh = p.to_trimesh()
            assert mesh.is_watertight and mesh.is_convex, s.name
            assert p.volume > obj.MIN_PART_VOLUME
        assert lo - 1e-9 <= s.extent.max() <= hi + 1e-9, s.name
        assert obj.MASS_RANGE[0] <= s.mass <= obj.MASS_RANGE[1]
        assert obj.FRICTION_RANGE[0] <= s.friction <= obj.FRICTION_RANGE[1]
        assert np.isclose(s.part_masses.sum(), s.mass)
        # the object frame's origin is the parts' volume-weighted centre of mass
        vol = np.array([p.volume for p in s.parts])
        com = (vol[:, None] * np.array([p.centroid for p in s.parts])).sum(0) / vol.sum()
        assert np.abs(com).max() < 1e-9
        assert np.isclose(s.radius, np.linalg.norm(s.mesh().vertices, axis=1).max())


def test_compound_parts_overlap_and_union_volume(shapes):
    rng = np.random.default_rng(0)
    for s in [s for s in shapes if s.kind == "compound"][:6]:
        # every part after the first has its centroid inside an earlier part: connected
        for k in range(1, len(s.parts)):
            depth = [p.signed_distance_bound(s.parts[k].centroid[None])[0] for p in s.parts[:k]]
            assert min(depth) < 0, s.name
        # the exact union volume against a Monte-Carlo estimate
        v = s.mesh().vertices
        lo, hi = v.min(0), v.max(0)
        x = rng.uniform(lo, hi, size=(100_000, 3))
        inside = np.min([p.signed_distance_bound(x) for p in s.parts], axis=0) < 0
        estimate = inside.mean() * np.prod(hi - lo)
        assert abs(s.volume - estimate) < 0.02 * estimate
        assert s.volume < sum(p.volume for p in s.parts)
    cube = obj.get("sym-cube")
    assert np.isclose(cube.volume, 0.06**3)


def test_no_symmetric_shape_in_training(shapes):
    for s in shapes:
        if s.split in ("train", "held-out"):
            assert not s.symmetric and s.symmetry >= obj.SYMMETRY_THRESHOLD, s.name
    # recomputed with another generator, the lowest train scores stay above the threshold
    lowest = sorted(obj.objects("train"), key=lambda s: s.symmetry)[:3]
    for s in lowest:
        assert obj.symmetry_score(s, 7) >= obj.SYMMETRY_THRESHOLD, s.name


def test_symmetric_set_is_flagged_in_any_pose():
    for s in obj.objects("symmetric"):
        assert s.symmetric and s.symmetry < obj.SYMMETRY_THRESHOLD, s.name
        for seed in (1, 2):
            rot = Rotation.random(random_state=seed).as_matrix()
            moved = [obj.ObjectPart(p.vertices @ rot.T + 0.002, p.faces) for p in s.parts]
            assert obj.symmetry_score(moved, seed) < obj.SYMMETRY_THRESHOLD, s.name
    # shapes with a symmetry axis the candidates do not list (5-fold) are found too
    prism = trimesh.creation.cylinder(radius=0.03, height=0.045, sections=5)
    rot = Rotation.random(random_state=3).as_matrix()
    part = obj.ObjectPart((prism.vertices - prism.center_mass) @ rot.T, prism.faces)
    assert obj.symmetry_score([part], 0) < obj.SYMMETRY_THRESHOLD


def test_surface_points_on_the_union_surface(shapes):
    compound = next(s for s in shapes if len(s.parts) == 3)
    pts = obj.surface_points(compound, 2000, seed=3)
    assert pts.shape == (2000, 3)
    assert np.array_equal(pts, obj.surface_points(compound, 2000, seed=3))
    sdf = np.stack([p.signed_distance_bound(pts) for p in compound.parts])
    scale = compound.radius
    assert np.abs(sdf.min(axis=0)).max() < 1e-9 * scale  # on some part's surface ...
    assert (sdf > -1e-9 * scale).all()  # ... and inside none
    # area-weighted: a cube's six faces get a sixth each
    cube = obj.get("sym-cube")
    pts = obj.surface_points(cube, 6000, seed=0)
    axis = np.argmax(np.abs(pts), axis=1)
    face = 2 * axis + (pts[np.arange(len(pts)), axis] > 0)
    assert np.allclose(np.bincount(face, minlength=6) / len(pts), 1 / 6, atol=0.02)


def test_scaled_shape_keeps_density_and_shape(shapes):
    s = shapes[1]
    big = obj.scaled(s, 1.05)
    assert big.name == f"{s.name}@1.05" and obj.scaled(s, 1.0) is s
    np.testing.assert_allclose(big.vertices, 1.05 * s.vertices)
    assert big.mass == pytest.approx(s.mass * 1.05**3)
    assert big.volume == pytest.approx(s.volume * 1.05**3, rel=1e-9)
    np.testing.assert_allclose(big.part_masses, s.part_masses * 1.05**3)
    with pytest.raises(ValueError, match="scale factor"):
        obj.scaled(s, 0.0)


def test_bad_split_and_name_refused():
    with pytest.raises(ValueError, match="'bogus'.*train, held-out, symmetric, all"):
        obj.objects("bogus")
    with pytest.raises(KeyError, match="'nope'.*convex-000"):
        obj.get("nope")


# ---------------------------------------------------------------------------- MuJoCo


def _scene() -> tuple[mujoco.MjSpec, mujoco.MjsBody]:
    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    body = spec.worldbody.add_body(name="object", pos=[0, 0, 0.1])
    body.add_freejoint()
    return spec, body


_QUAT = np.array([0.8, 0.3, 0.5, 0.1]) / np.linalg.norm([0.8, 0.3, 0.5, 0.1])
_STEPS = 1200  # 2.4 s: every shape comes to rest


def _direct(shape: obj.ObjectShape) -> mujoco.MjModel:
    spec, body = _scene()
    obj.add_to_spec(spec, body, shape, prefix="obj/")
    return spec.compile()


def _rest(m: mujoco.MjModel) -> np.ndarray:
    d = mujoco.MjData(m)
    d.qpos[3:7] = _QUAT
    mujoco.mj_forward(m, d)
    mujoco.mj_step(m, d, nstep=_STEPS)
    return d.qpos.copy()


def _contacts(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """The mass matrix and the sorted contact (dist, pos) of the object pressed into the plane."""
    d = mujoco.MjData(m)
    d.qpos[:3] = [0.01, -0.02, 0.0]
    d.qpos[3:7] = _QUAT
    mujoco.mj_forward(m, d)
    dense = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, d, dense)
    con = np.array(sorted((c.dist, *c.pos) for c in d.contact[: d.ncon]))
    return dense, con


def test_add_to_spec_masses_and_mesh_frame(shapes):
    compound = next(s for s in shapes if len(s.parts) == 3)
    m = obj.compile_shape(compound)
    assert m.ngeom == 3 and np.isclose(m.body_mass[1], compound.mass)
    assert np.allclose(m.geom_friction[:, 0], compound.friction)
    # MuJoCo re-centres each mesh at its centroid: geom_pos is that centroid in the body frame
    for k, p in enumerate(compound.parts):
        assert np.allclose(m.geom_pos[k], p.centroid, atol=1e-6)
    assert np.abs(m.body_ipos[1]).max() < 1e-6  # the object frame is the centre of mass


def _template(shapes, kind: str) -> tuple[mujoco.MjModel, list[str]]:
    """The all-meshes model: slots by add_object_slots (a 3-part shape as compiled), or
    custom slots that all show the cube, as an env might build them (the compiler then flags
    the geoms and the inertia "same frame" as the body)."""
    spec, body = _scene()
    if kind == "slots":
        slots = obj.add_object_slots(spec, body, shapes, prefix="obj/")
    else:
        for s in shapes:
            obj.add_mesh_assets(spec, s, prefix="obj/")
        body.simple = False  # else the cube makes it "simple": a diagonal mass matrix
        cube = obj.mesh_name(obj.get("sym-cube"), 0, prefix="obj/")
        slots = [f"slot{k}" for k in range(obj.MAX_PARTS)]
        for name in slots:
            body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_MESH, meshname=cube)
    return spec.compile(), slots


@pytest.mark.parametrize("kind", ["slots", "custom"])
def test_per_world_shape_swap_matches_direct_models(shapes, kind):
    two = next(s for s in shapes if len(s.parts) == 2)
    three = next(s for s in shapes if len(s.parts) == 3)
    held = obj.objects("held-out")[0]
    picks = [shapes[0], two, three, held, *obj.objects("symmetric")]
    model, slots = _template(shapes, kind)
    bid = model.body("object").id
    if kind == "custom":  # the shortcuts the swap must undo
        assert model.body_sameframe[bid] and model.geom_sameframe[model.geom(slots[0]).id]
    assert (model.mesh_graphadr >= 0).all()  # every mesh can collide (convex inertia)
    table = obj.shape_table(
        picks, obj.find_mesh_ids(model, shapes, "obj/"), prefix="obj/", model=model
    )
    assert table["geom_dataid"].shape == (len(picks), obj.MAX_PARTS)
    obj.widen_bounds(model, table, slots)  # before the Batch copies the model
    batch = Batch(model, len(picks), nthread=1)
    obj.apply_to_batch(batch, table, np.arange(len(picks)), "object", slots)
    batch.reset()
    qpos = batch.bind("qpos")
    qpos[:, 3:7] = _QUAT
    batch.forward()
    batch.step(nstep=_STEPS)
    gids = [model.geom(n).id for n in slots]
    for k, s in enumerate(picks):
        direct = _direct(s)
        # the same resting height (a cube tumbling over an edge may roll elsewhere: MuJoCo's
        # same-frame shortcut in the direct model rounds differently, chaos does the rest)
        assert abs(qpos[k, 2] - _rest(direct)[2]) < 1e-3, s.name
        # the world's model fields are the direct model's
        world = batch.get_model(k)
        for j in range(len(s.parts)):
            g, h = gids[j], 1 + j  # the direct model's geom 0 is the plane
            mesh = mujoco.mj_id2name(world, mujoco.mjtObj.mjOBJ_MESH, world.geom_dataid[g])
            assert mesh == mujoco.mj_id2name(
                direct, mujoco.mjtObj.mjOBJ_MESH, direct.geom_dataid[h]
            )
            for name in ("pos", "quat", "size", "rbound", "aabb", "friction"):
                field = "geom_" + name
                assert np.allclose(getattr(world, field)[g], getattr(direct, field)[h]), field
        for name in obj.TABLE_BODY_FIELDS:
            assert np.allclose(getattr(world, name)[bid], getattr(direct, name)[1]), name
        # the same mass matrix and contacts at one pose
        mass, con = _contacts(world)
        mass_direct, con_direct = _contacts(direct)
        assert np.allclose(mass, mass_direct, rtol=1e-9, atol=1e-12), s.name
        assert con.shape == con_direct.shape and np.allclose(con, con_direct, atol=1e-9), s.name
        # the midphase boxes set_const rebuilt hold the shape (in the inertial frame)
        box = batch.expanded("bvh_aabb")[k, model.body_bvhadr[bid]]
        rot = _quat_mat(table["body_iquat"][k])
        local = (s.mesh().vertices - table["body_ipos"][k]) @ rot
        assert (np.abs(local - box[:3]) <= box[3:] + 1e-6).all(), s.name
    # a later set_const (mass randomisation, say) restores the compiled bounding radii,
    # which widen_bounds made large enough for every shape
    batch.set_const()
    assert (batch.expanded("geom_rbound")[:, gids] >= table["geom_rbound"]).all()
    assert (batch.expanded("geom_contype")[:, gids][~table["geom_used"]] == 0).all()
    # a swap of some worlds only (an env resetting the worlds that ended)
    before = batch.expanded("geom_dataid")[:, gids].copy()
    obj.apply_to_batch(batch, table, [2], "object", slots, ids=[0])
    after = batch.expanded("geom_dataid")[:, gids]
    assert np.array_equal(after[0], table["geom_dataid"][2])
    assert np.array_equal(after[1:], before[1:])
    assert np.isclose(batch.expanded("body_subtreemass")[0, bid], table["body_mass"][2])


def test_apply_to_model_and_refusals(shapes):
    picks = [shapes[1], shapes[0]]
    spec, body = _scene()
    slots = obj.add_object_slots(spec, body, shapes)
    model = spec.compile()
    table = obj.shape_table(picks, obj.find_mesh_ids(model, shapes), model=model)
    for k, s in enumerate(picks):
        obj.apply_to_model(model, table, k, "object", slots)
        assert abs(_rest(model)[2] - _rest(_direct(s))[2]) < 1e-3, s.name
        assert np.allclose(_contacts(model)[0], _contacts(_direct(s))[0], rtol=1e-9, atol=1e-12)
    with pytest.raises(IndexError, match="0..1"):
        obj.apply_to_model(model, table, 5, "object", slots)
    with pytest.raises(KeyError, match="convex-000/0"):
        obj.shape_table([shapes[0]], {})
    # a body compiled "simple" (diagonal mass matrix) cannot show other shapes
    spec, body = _scene()
    geoms = obj.add_to_spec(spec, body, obj.get("sym-cube"))
    with pytest.raises(ValueError, match="simple"):
        obj.apply_to_batch(Batch(spec.compile(), 1, nthread=1), table, [0], "object", geoms)
    # a slot compiled without collisions cannot be turned on per world
    spec, body = _scene()
    geoms = obj.add_to_spec(spec, body, shapes[1], contype=0, conaffinity=0)
    model = spec.compile()
    batch = Batch(model, 1, nthread=1)
    with pytest.raises(ValueError, match="contype = conaffinity = 0"):
        obj.apply_to_batch(batch, table, [0], "object", geoms)


# ---------------------------------------------------------------------------- CLI


def test_cli_list(capsys, shapes):
    assert main(["objects", "list", "--split", "symmetric"]) == 0
    out = capsys.readouterr().out
    assert "sym-cube" in out and "symmetry" in out and "convex-000" not in out
    line = next(ln for ln in out.splitlines() if ln.startswith("sym-cube"))
    assert "6.0x6.0x6.0" in line and "primitive" in line
    assert main(["objects", "list"]) == 0
    assert len([ln for ln in capsys.readouterr().out.splitlines() if "-0" in ln[:14]]) == 80


def test_cli_export_round_trip(tmp_path, shapes):
    out = tmp_path / "sym"
    assert main(["objects", "export", "--split", "symmetric", str(out), "--format", "obj"]) == 0
    summary = json.loads((out / "objects.json").read_text())
    assert [e["name"] for e in summary["objects"]] == [s.name for s in obj.objects("symmetric")]
    for entry in summary["objects"]:
        shape = obj.get(entry["name"])
        mesh = trimesh.load(out / entry["file"], force="mesh")
        assert np.allclose(mesh.extents, shape.extent, atol=1e-6)
        assert entry["symmetric"] and entry["mass_kg"] == round(shape.mass, 6)
    one = tmp_path / "one"
    assert main(["objects", "export", "compound-001", str(one)]) == 0
    mesh = trimesh.load(one / "compound-001.stl", force="mesh")
    assert len(mesh.faces) == sum(len(p.faces) for p in obj.get("compound-001").parts)


def test_cli_bad_input(capsys, tmp_path):
    assert main(["objects", "list", "--split", "bogus"]) == 2
    err = capsys.readouterr().err
    assert "'bogus'" in err and "held-out" in err
    assert main(["objects", "export", "nope", str(tmp_path)]) == 2
    assert "unknown object 'nope'" in capsys.readouterr().err
    assert main(["objects", "export", "sym-cube", str(tmp_path), "--format", "ply"]) == 2
    assert "'ply'" in capsys.readouterr().err
    assert main(["objects", "export", "--split", "train"]) == 2
    assert main(["objects", "bogus"]) == 2
