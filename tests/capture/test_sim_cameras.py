"""Simulated rig: lens model, ChArUco rendering and depth against known geometry."""

import cv2
import numpy as np
import pytest

from capture.sim import charuco
from capture.sim.cameras import COLOR_720P, DEPTH_NFOV, lab_rig, rig_document
from capture.sim.depth import DepthNoise, render_depth
from schemas import rig


def test_rig_document_is_a_valid_rig():
    cams = lab_rig(scale=0.5, seed=3)
    assert rig.CONTRACT.validate(rig_document(cams)) == []
    assert len({c.serial for c in cams}) == 4
    assert cams[0].color.width == 640 and cams[0].depth.width == 320
    assert lab_rig(seed=3)[0].serial == cams[0].serial != lab_rig(seed=4)[0].serial


@pytest.mark.parametrize("intr", [COLOR_720P, DEPTH_NFOV, COLOR_720P.scaled(0.5)])
def test_pixel_rays_invert_the_lens_model(intr):
    rays = intr.pixel_rays()
    u, v = np.meshgrid(np.arange(intr.width), np.arange(intr.height))
    pix = np.stack([u, v], axis=-1).reshape(-1, 2)[::53]
    back = intr.project(rays.reshape(-1, 3)[::53] * 2.5)
    np.testing.assert_allclose(back, pix, atol=1e-6)
    assert abs(np.linalg.norm(rays, axis=-1) - 1).max() < 1e-12


def test_rendered_board_is_detected_where_the_ground_truth_projects():
    """OpenCV's ChArUco detector finds the corners within 1 px of the projection of
    the known 3D corners, in at least two cameras for every pose."""
    cams = lab_rig(scale=1.0, seed=0)
    poses = charuco.board_poses(4, seed=2, camera_positions=np.array(
        [c.world_from_color[:3, 3] for c in cams]))
    det = cv2.aruco.CharucoDetector(charuco.opencv_board())
    corners = charuco.board_corners()
    for pose in poses:
        seen = 0
        for c in cams:
            img, mask = charuco.render_board(c, pose)
            cc, ids, _, _ = det.detectBoard(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
            if ids is None or len(ids) < 6:
                continue
            pw = corners[ids.ravel()] @ pose[:3, :3].T + pose[:3, 3]
            cw = np.linalg.inv(c.world_from_color)
            px = c.color.project(pw @ cw[:3, :3].T + cw[:3, 3])
            assert np.linalg.norm(px - cc.reshape(-1, 2), axis=1).max() < 1.0
            seen += 1
        assert seen >= 2


def test_depth_pixels_are_the_distance_to_the_known_floor():
    """A floor at y = 0 seen by a rig camera: every valid depth pixel is the z of the
    ray's floor hit, within 5 sigma of the noise model; invalid pixels are 0."""
    cam = lab_rig(scale=0.5, seed=1)[0]
    floor_v = np.array([[-10, 0, -10], [10, 0, -10], [10, 0, 10], [-10, 0, 10.0]])
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])
    rng = np.random.default_rng(0)
    noise = DepthNoise()
    depth, clean = render_depth(cam.depth, cam.world_from_depth, [(floor_v, floor_f)], rng,
                                noise)
    rays = cam.depth.pixel_rays() @ cam.world_from_depth[:3, :3].T
    origin = cam.world_from_depth[:3, 3]
    t = -origin[1] / rays[..., 1]
    z_true = np.where(t > 0, t * cam.depth.pixel_rays()[..., 2], np.nan)
    z_true[z_true > 5.46] = np.nan
    ok = np.isfinite(clean)
    np.testing.assert_allclose(clean[ok], z_true[ok], atol=1e-4)
    valid = depth > 0
    assert valid.mean() > 0.2  # the floor within range fills the lower part of the view
    err_mm = depth[valid] - 1000 * z_true[valid]
    sigma = noise.sigma_mm(z_true[valid])
    assert np.all(np.abs(err_mm) < 5 * sigma + 0.5)  # rounding to mm adds 0.5
    assert 0.5 < np.std(err_mm / sigma) < 1.5  # the noise is there, at its stated size
    again, _ = render_depth(cam.depth, cam.world_from_depth, [(floor_v, floor_f)],
                            np.random.default_rng(0), noise)
    np.testing.assert_array_equal(depth, again)  # seeded


def test_ir_amplitude_falls_off_with_range_and_incidence():
    """The active-IR image of a known floor: IR_GAIN x cos(incidence) / range^2 within
    5 sigma of its shot noise (sigma = sqrt(amplitude + 1)), at that noise's size, and 0
    where the ray meets nothing."""
    from capture.sim.depth import IR_GAIN

    cam = lab_rig(scale=0.5, seed=1)[0]
    floor_v = np.array([[-10, 0, -10], [10, 0, -10], [10, 0, 10], [-10, 0, 10.0]])
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])
    _, _, ir = render_depth(cam.depth, cam.world_from_depth, [(floor_v, floor_f)],
                            np.random.default_rng(3), DepthNoise(), ir=True)
    rays = cam.depth.pixel_rays() @ cam.world_from_depth[:3, :3].T  # unit, world
    t = -cam.world_from_depth[1, 3] / rays[..., 1]
    hit = t > 0
    hit &= np.all(np.abs(cam.world_from_depth[:3, 3] + np.where(hit, t, 0)[..., None] * rays)
                  [..., [0, 2]] <= 10, axis=-1)  # within the floor's 20 m square
    a = IR_GAIN * np.abs(rays[..., 1][hit]) / t[hit] ** 2
    z = (ir[hit] - a) / np.sqrt(a + 1.0)
    assert hit.mean() > 0.3 and not ir[~hit].any()
    assert np.all(np.abs(z) < 5.0 + 0.5 / np.sqrt(a + 1.0))  # rounding adds 0.5
    assert 0.8 < np.std(z) < 1.2 and abs(np.mean(z)) < 0.05


def test_flying_pixels_lie_between_the_silhouette_and_the_background():
    """With flying pixels off, depth edges are invalid; on, that share of edge pixels
    reports a depth between the box's front and the floor behind it."""
    import trimesh

    cam = lab_rig(1, scale=0.5, seed=2)[0]
    floor_v = np.array([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6.0]])
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])
    box = trimesh.creation.box(extents=(0.8, 0.8, 0.8))
    scene = [(floor_v, floor_f), (box.vertices + [0, 0.4, 0], box.faces)]
    off, clean = render_depth(cam.depth, cam.world_from_depth, scene,
                              np.random.default_rng(0), DepthNoise())
    on, _ = render_depth(cam.depth, cam.world_from_depth, scene, np.random.default_rng(0),
                         DepthNoise(flying_pixels=0.5))
    import cv2

    z = np.where(np.isfinite(clean), clean, 0).astype(np.float32)
    k = np.ones((3, 3), np.uint8)
    far, near = cv2.dilate(z, k), cv2.erode(z, k)
    edge = ((far - z > 0.05) | (z - near > 0.05)) & np.isfinite(clean) & (near > 0)
    assert edge.sum() > 50                                   # the box's silhouette
    assert not (off[edge] > 0).any()                          # off: edges are invalid
    kept = edge & (on > 0)
    assert 0.35 < kept.sum() / edge.sum() < 0.65             # about half kept
    between = (on[kept] / 1000 >= near[kept] - 0.01) & (on[kept] / 1000 <= far[kept] + 0.01)
    assert between.all()
    mixed = (on[kept] / 1000 > near[kept] + 0.02) & (on[kept] / 1000 < far[kept] - 0.02)
    assert mixed.mean() > 0.5                                 # not just one surface or other
    anywhere = (far - z > 0.05) | (z - near > 0.05)
    np.testing.assert_array_equal(on[~anywhere], off[~anywhere])  # the rest is untouched


def test_culled_raycasting_equals_casting_every_pixel(standin):
    """The renderer intersects the floor analytically and casts only the pixels whose
    rays can reach the body and object: the hits equal those of casting every pixel
    into every mesh (open3d's BVH), for depth and colour cameras of the whole rig."""
    import trimesh

    from capture.sim.depth import INVALID_ID, Scene

    floor_v = np.array([[-6, 0, -6], [6, 0, -6], [6, 0, 6], [-6, 0, 6.0]])
    floor_f = np.array([[0, 2, 1], [0, 3, 2]])
    body = standin.forward(np.random.default_rng(0).normal(scale=0.2, size=156), None,
                           np.array([0.3, 0.9, -0.2])).vertices
    box = trimesh.creation.box(extents=(0.5, 0.4, 0.3))
    separate = 0
    for at in ([0.6, 0.5, 0.1], [-1.6, 0.3, 1.3]):  # held by the body; apart from it
        meshes = [(floor_v, floor_f), (body, standin.faces), (box.vertices + at, box.faces)]
        fast, ref = Scene.of(meshes), Scene.of(meshes, reference=True)
        assert fast.floor is not None and ref.floor is None
        for cam in lab_rig(4, scale=0.5, seed=0):
            views = ((cam.depth, cam.world_from_depth), (cam.color, cam.world_from_color))
            for intr, pose in views:
                a, _ = fast.cast_camera(intr, pose)
                b, _ = ref.cast_camera(intr, pose)
                separate += len(a["blocks"]) > 1
                cast = sum((r.stop - r.start) * (c.stop - c.start) for r, c in a["blocks"])
                assert cast < 0.5 * b["t_hit"].size  # the floor is not cast
                hit = np.isfinite(b["t_hit"])
                assert 0.3 < hit.mean() < 1.0
                np.testing.assert_array_equal(np.isfinite(a["t_hit"]), hit)
                np.testing.assert_allclose(a["t_hit"][hit], b["t_hit"][hit], atol=1e-5)
                np.testing.assert_array_equal(a["geometry_ids"], b["geometry_ids"])
                assert set(np.unique(b["geometry_ids"])) <= {0, 1, 2, INVALID_ID}
                assert {0, 1} <= set(np.unique(b["geometry_ids"]))
                np.testing.assert_allclose(a["cos"], b["cos"], atol=1e-6)
    assert separate > 0  # the object apart from the body: two blocks, cast separately
