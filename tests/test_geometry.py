"""Phalanx styles (procedural and STL), the Solid operations, and custom styles in a config."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from handpipe.model.geometry import Solid, canonical_shape, inertial, link_mesh
from handpipe.model.templates import BUILTIN_STYLES, shipped_styles

L, W, H = 0.04, 0.018, 0.015


@pytest.mark.parametrize("style", BUILTIN_STYLES + tuple(shipped_styles()))
def test_every_style_fits_the_phalanx_box(style):
    entry = shipped_styles().get(style)
    mesh = canonical_shape(style, entry, "middle", L, W, H)
    assert mesh.is_watertight and mesh.is_volume
    np.testing.assert_allclose(mesh.bounds, [[0, -H / 2, -W / 2], [L, H / 2, W / 2]], atol=1e-9)
    knuckle = canonical_shape(style, entry, "base", 0.0, W, H)
    assert knuckle.is_watertight
    np.testing.assert_allclose(knuckle.extents.max(), 0.9 * min(W, H), rtol=1e-2)


def test_capsule_and_cylinder_volumes():
    cyl = canonical_shape("cylinder", None, "middle", L, W, H)
    # An elliptic cylinder: pi * (W/2)(H/2) * L, within the 24-gon's discretisation.
    exact = np.pi * W / 2 * H / 2 * L
    polygon = 24 / 2 * np.sin(2 * np.pi / 24) / np.pi  # inscribed 24-gon area / circle area
    assert cyl.volume == pytest.approx(exact * polygon, rel=1e-9)
    cap = canonical_shape("capsule", None, "middle", L, W, H)
    assert exact * 0.8 < cap.volume < exact


def test_solid_plus_resize_and_change_of_frame(tmp_path):
    a = Solid(trimesh.creation.box(extents=[1, 1, 1]))
    b = a.transformed(np.array([[1, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    both = a + b
    assert both.volume == pytest.approx(2.0)
    np.testing.assert_allclose(both.extents, [3, 1, 1])
    small = both.resize([0.3, 0.1, 0.2])
    np.testing.assert_allclose(small.extents, [0.3, 0.1, 0.2])
    assert small.volume == pytest.approx(2.0 * (0.1 * 0.1 * 0.2))
    path = tmp_path / "s.stl"
    small.save(path)
    back = Solid.from_stl(path)
    np.testing.assert_allclose(back.extents, small.extents, atol=1e-6)


def test_user_stl_style_from_one_yaml_entry(tmp_path):
    from handpipe.compile.build import build
    from handpipe.model.resolve import load_hand

    # A CAD part modelled in millimetres along its y axis: 10 x 50 x 8 mm.
    part = trimesh.creation.box(extents=[10, 50, 8])
    part.export(tmp_path / "pad.stl")
    (tmp_path / "hand.yaml").write_text(
        "name: styled\nunits: mm\nangles: deg\n"
        "styles:\n  pad: {distal: pad.stl, axis: y}\n"
        "fingers:\n  - {name: a, type: index2, lengths: [40, 30], width: 16, height: 12, style: pad}\n"
    )
    spec = load_hand(tmp_path / "hand.yaml")
    f = spec.finger("a")
    assert f.phalanx_types == ("proximal", "distal")
    # Only the distal phalanx has an STL; the proximal falls back to a procedural shape.
    distal = link_mesh(f, 1, spec.styles["pad"])
    np.testing.assert_allclose(distal.bounds, [[0, -0.006, -0.008], [0.030, 0.006, 0.008]], atol=1e-12)
    art = build(spec, tmp_path / "out")
    back = trimesh.load_mesh(art.mesh_dir / "a_l2.stl")
    np.testing.assert_allclose(back.extents, [0.030, 0.012, 0.016], atol=1e-7)
    assert art.summary["mass_kg"]["a_l2"] == pytest.approx(1200 * 0.030 * 0.012 * 0.016, rel=1e-6)


def test_open_mesh_gets_hull_inertia():
    box = trimesh.creation.box(extents=[0.02, 0.01, 0.01])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-2], process=False)
    assert not open_box.is_volume
    props = inertial(open_box, 1000.0)
    assert props.mass == pytest.approx(1000 * 0.02 * 0.01 * 0.01)


def _hand_with_low_thumb(palm: dict):
    from handpipe.config.hand import HandConfig
    from handpipe.model.resolve import resolve_hand

    cfg = {
        "name": "low_thumb", "units": "mm", "angles": "deg",
        "palm": {"margin": 2, "length": 65, **palm},
        "fingers": [
            {"name": "index", "type": "index1", "lengths": [45, 25, 18], "base": {"xyz": [-20, 0, 0]}},
            {"name": "middle", "type": "index1", "lengths": [48, 28, 19], "base": {"xyz": [0, 0, 4]}},
            {"name": "thumb", "type": "thumb1", "lengths": [40, 32, 25], "base": {"xyz": [-30, -6, -72]}},
        ],
    }
    return resolve_hand(HandConfig.model_validate(cfg))


def test_the_palm_length_is_measured_from_the_fingers_not_a_low_thumb():
    """Issue 16: a thumb mounted 72 mm below the fingers carried the palm 65 mm below itself
    (142 mm long) and buried it. The length now counts from the lowest base of the fingers that
    are not thumbs; the palm still spans the thumb's base; ``length_from`` brings the old rule back."""
    from handpipe.model.geometry import palm_mesh

    hand = _hand_with_low_thumb({})
    assert hand.palm.length_from == ("index", "middle")
    lo = palm_mesh(hand).bounds[0, 2]
    thumb_z = float(hand.finger("thumb").mount[2, 3])
    # The fingers' bases lie in the hand's x-y plane at z = 0 and 4 mm: 65 mm below the lower one
    # is z = -65 mm; the thumb's base (z = -72 mm) reaches a little lower, and the palm spans it.
    assert -0.065 - 0.015 < lo <= thumb_z + 1e-9
    old = palm_mesh(_hand_with_low_thumb({"length_from": ["index", "middle", "thumb"]}))
    assert old.bounds[0, 2] == pytest.approx(lo - 0.065, abs=0.002)  # the old rule: 65 mm below the thumb


def test_made_once_shapes_and_inertias_are_copies_and_follow_the_mesh():
    """canonical_shape and inertial keep what they made (a fit rebuilds the same links at every
    evaluation); what they hand out is a copy, and another mesh or density gets its own values."""
    from handpipe.model.geometry import _mesh_inertial

    a = canonical_shape("box", None, "middle", L, W, H)
    a.apply_translation([1.0, 0.0, 0.0])  # a caller changing its mesh ...
    b = canonical_shape("box", None, "middle", L, W, H)
    np.testing.assert_allclose(b.bounds, [[0, -H / 2, -W / 2], [L, H / 2, W / 2]], atol=1e-12)  # ... changes no other
    # The face normals trimesh made with the primitive travel with it (the STL's bytes keep them).
    fresh = trimesh.creation.box(extents=[L, H, W])
    fresh.apply_translation([L / 2, 0.0, 0.0])
    assert trimesh.exchange.stl.export_stl(b) == trimesh.exchange.stl.export_stl(fresh)
    m = inertial(b, 1000.0)
    m.inertia[0, 0] = -1.0  # a caller changing its copy
    again = inertial(b, 1000.0)
    direct = _mesh_inertial(b, 1000.0)
    assert again.mass == direct.mass and np.array_equal(again.inertia, direct.inertia) and np.array_equal(again.com, direct.com)
    # the analytic box: m = rho L H W, Ixx = m (H^2 + W^2) / 12
    assert again.mass == pytest.approx(1000.0 * L * H * W, rel=1e-12)
    assert again.inertia[0, 0] == pytest.approx(again.mass * (H * H + W * W) / 12, rel=1e-9)
    assert inertial(b, 2000.0).mass == pytest.approx(2 * again.mass, rel=1e-12)
    b.apply_translation([0.01, 0.0, 0.0])  # another mesh: another centre of mass
    np.testing.assert_allclose(inertial(b, 1000.0).com, again.com + [0.01, 0.0, 0.0], atol=1e-12)
