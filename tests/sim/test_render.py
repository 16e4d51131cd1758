import math

import numpy as np
import pytest

from raist.data.vocab import CATEGORIES
from raist.sim.camera import default_intrinsics
from raist.sim.render import CLASS_DIMENSIONS, RenderConfig, Renderer, sample_agent_color
from raist.sim.scene import (
    CAMERA_FORWARD,
    CAMERA_HEIGHT,
    AgentState,
    EgoState,
    FrameScene,
    RoadGeometry,
    TrafficLight,
)

K = default_intrinsics()
W, H = 356, 200
EGO = EgoState(x=0.0, y=-1.75, heading=0.0, speed=5.0)  # driving east on the right lane
CAM_X = EGO.x + CAMERA_FORWARD


def make_road() -> RoadGeometry:
    return RoadGeometry(
        roads=[np.array([[-20, -7], [100, -7], [100, 7], [-20, 7]], float)],
        sidewalks=[np.array([[-20, 7], [100, 7], [100, 10], [-20, 10]], float),
                   np.array([[-20, -10], [100, -10], [100, -7], [-20, -7]], float)],
        crossings=[np.array([[14, -7], [18, -7], [18, 7], [14, 7]], float)],
        lane_markings=[np.array([[-20, 0.0], [12, 0.0]])],
        stop_lines=[np.array([[12, -7], [12, 0]])],
        bounds=(-20, -20, 100, 20),
    )


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(make_road(), K, W, H, seed=3)


def agent(tid: int, name: str, forward: float, right: float = 0.0, heading: float = 0.0,
          color: tuple[int, int, int] = (200, 30, 30)) -> AgentState:
    L, Wd, Hh = CLASS_DIMENSIONS[name]
    return AgentState(tid, CATEGORIES.index(name), CAM_X + forward, EGO.y - right, heading,
                      L, Wd, Hh, color)


def test_output_types(renderer):
    scene = FrameScene(EGO, [agent(1, "car", 15.0), agent(2, "person", 8.0, right=3.0)])
    fr = renderer.render(scene)
    assert fr.rgb.shape == (H, W, 3) and fr.rgb.dtype == np.uint8
    assert fr.depth.shape == (H, W) and fr.depth.dtype == np.float32
    assert fr.instance.shape == (H, W) and fr.instance.dtype == np.int32
    assert fr.boxes.shape == (2, 4) and fr.boxes.dtype == np.float32
    assert fr.in_view.dtype == bool and fr.visible_fraction.dtype == np.float32
    assert fr.position_cam.shape == (2, 3) and fr.position_cam.dtype == np.float32
    np.testing.assert_allclose(fr.position_cam[0], [0.0, CAMERA_HEIGHT - 0.75, 15.0], atol=1e-5)
    assert set(np.unique(fr.instance)) == {0, 1, 2}


def test_ground_depth_is_the_ray_plane_value_and_sky_is_far(renderer):
    fr = renderer.render(FrameScene(EGO, []))
    assert (fr.depth[:101] == renderer.config.sky_depth).all()  # rows up to the horizon cy = 100
    for v in (101, 120, 160, 199):
        expected = CAMERA_HEIGHT * 178.0 / (v - 100.0)
        np.testing.assert_allclose(fr.depth[v], min(expected, 1e3), rtol=1e-5)


def test_ground_colours_come_from_the_map(renderer):
    cfg = renderer.config.road
    fr = renderer.render(FrameScene(EGO, []))
    # bottom row centre: 1.5 * 178 / 99 = 2.7 m ahead, on the asphalt of the ego lane
    assert np.abs(fr.rgb[199, 178].astype(int) - cfg.asphalt).max() <= 12
    # row 117 meets the road 1.5 * 178 / 17 = 15.7 m ahead: world x 16.2, inside the zebra
    row = fr.rgb[117, 60:300].astype(int).mean(axis=1)
    assert row.max() > 200 and row.min() < 110  # bright stripes and dark asphalt between
    bright = row > 200  # paint (sidewalks are ~165)
    assert 12 <= np.count_nonzero(np.diff(bright.astype(int)) == 1) <= 15  # 0.5 m stripes
    # row 106 meets the road 44.5 m ahead, past the crossing: no stripes
    assert fr.rgb[106, 160:195].astype(int).mean(axis=1).max() < 140
    # sky above the horizon is blue-ish
    assert fr.rgb[10, 178, 2] > fr.rgb[10, 178, 0]


def test_box_agrees_with_instance_map(renderer):
    agents = [agent(1, "car", 12.0, right=-1.0, heading=0.4), agent(2, "truck", 25.0, right=6.0),
              agent(3, "person", 7.0, right=-3.0, heading=1.2)]
    fr = renderer.render(FrameScene(EGO, agents))
    for i in range(3):
        ys, xs = np.nonzero(fr.instance == i + 1)
        assert fr.in_view[i] and fr.visible_fraction[i] == 1.0
        # instance pixels are pixel centres; the box spans the continuous extent
        np.testing.assert_allclose([xs.min(), ys.min()], fr.boxes[i, :2], atol=1.5)
        np.testing.assert_allclose([xs.max() + 1, ys.max() + 1], fr.boxes[i, 2:], atol=1.5)


def test_depth_at_agent_pixels_matches_its_distance(renderer):
    ped = agent(1, "person", 10.0)  # seen from behind: only its rear face shows
    fr = renderer.render(FrameScene(EGO, [ped]))
    d = fr.depth[fr.instance == 1]
    assert d.size > 100
    np.testing.assert_allclose(d, 10.0 - 0.25, rtol=1e-4)
    # a car at an angle: depth varies across its faces, inside its corners' range
    car = agent(2, "car", 12.0, heading=0.6)
    fr = renderer.render(FrameScene(EGO, [car]))
    d = fr.depth[fr.instance == 1]
    zc = fr.position_cam[0, 2]
    assert d.min() >= zc - 2.6 and d.max() <= zc + 2.6 and d.max() - d.min() > 1.0


def test_agent_behind_a_truck_is_occluded(renderer):
    ped = agent(2, "person", 20.0, right=0.9)
    truck = agent(1, "truck", 9.0)
    alone = renderer.render(FrameScene(EGO, [ped]))
    both = renderer.render(FrameScene(EGO, [ped, truck]))
    assert alone.visible_fraction[0] == 1.0
    assert both.in_view[0] and 0.0 <= both.visible_fraction[0] < 0.5
    np.testing.assert_array_equal(both.boxes[0], alone.boxes[0])  # boxes are amodal
    # order in the list does not matter, only distance
    swapped = renderer.render(FrameScene(EGO, [truck, ped]))
    np.testing.assert_array_equal(swapped.instance == 1, both.instance == 2)
    hidden = renderer.render(FrameScene(EGO, [agent(2, "person", 20.0), truck]))
    assert hidden.visible_fraction[0] == 0.0 and not (hidden.instance == 1).any()


def test_agent_behind_the_ego_is_not_in_view(renderer):
    fr = renderer.render(FrameScene(EGO, [agent(1, "car", -10.0), agent(2, "car", 10.0)]))
    assert not fr.in_view[0] and fr.in_view[1]
    np.testing.assert_array_equal(fr.boxes[0], 0.0)
    assert fr.visible_fraction[0] == 0.0
    assert not (fr.instance == 1).any()
    assert fr.position_cam[0, 2] == pytest.approx(-10.0)


def test_agent_beside_the_camera_is_clipped_at_the_near_plane(renderer):
    truck = agent(1, "truck", 0.0, right=3.0)  # from 4 m behind to 4 m ahead
    fr = renderer.render(FrameScene(EGO, [truck]))
    assert fr.in_view[0]
    assert fr.boxes[0, 2] == W and fr.visible_fraction[0] > 0.9
    assert (fr.depth[fr.instance == 1] >= renderer.config.near - 1e-3).all()


def test_traffic_light_shows_its_state(renderer):
    def lamp_rgb(state: str, lamp: int) -> np.ndarray:
        light = TrafficLight(CAM_X + 12.0, EGO.y - 2.0, state)  # 2 m right of the camera
        fr = renderer.render(FrameScene(EGO, [], [light]))
        cfg = renderer.config
        h = cfg.light_pole_height - cfg.light_head_height / 3 * (lamp + 0.5)
        u = 178 + 178 * 2.0 / 12.0
        v = 100 + 178 * (CAMERA_HEIGHT - h) / 12.0
        assert fr.instance.max() == 0
        assert fr.depth[int(round(v)), int(round(u))] == pytest.approx(12.0, rel=1e-4)
        return fr.rgb[int(round(v)), int(round(u))].astype(int)

    red, green = lamp_rgb("r", 0), lamp_rgb("G", 2)
    assert red[0] > 200 and red[1] < 80
    assert green[1] > 180 and green[0] < 80
    assert lamp_rgb("g", 0)[0] < 80  # the red lamp is dark when green shows


def test_same_seed_same_frame_and_colours_vary():
    scene = FrameScene(EGO, [agent(1, "bus", 20.0, right=-3.0)])
    a = Renderer(make_road(), K, W, H, seed=1).render(scene)
    b = Renderer(make_road(), K, W, H, seed=1).render(scene)
    np.testing.assert_array_equal(a.rgb, b.rgb)
    rng = np.random.default_rng(0)
    colours = {sample_agent_color(2, rng) for _ in range(20)}
    assert len(colours) > 5


def test_bad_input():
    with pytest.raises(ValueError, match="K must be"):
        Renderer(make_road(), np.eye(2), W, H)
    with pytest.raises(ValueError, match="image size"):
        Renderer(make_road(), K, 0, H)
    bad = make_road()
    bad.roads.append(np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"\[P, 2\]"):
        Renderer(bad, K, W, H, config=RenderConfig())
    assert math.isfinite(CAMERA_HEIGHT)


def test_pedestrian_beside_a_long_bus_is_in_front_of_it(renderer):
    # bus on the right from 5 to 17 m ahead, its left side 1 m right of the camera; a pedestrian
    # 10 m ahead, 0.6 m right: nearer than the bus side behind it, though the bus's nearest
    # point (5 m) is nearer than the pedestrian's
    bus = agent(1, "bus", 11.0, right=1.0 + 2.55 / 2)
    ped = agent(2, "person", 10.0, right=0.6)
    fr = renderer.render(FrameScene(EGO, [bus, ped]))
    assert fr.visible_fraction[1] > 0.95
    u = int(178 + 178 * 0.85 / 9.75)  # a column through the right part of the pedestrian
    v = int(100 + 178 * 0.5 / 9.75)  # a row at 1 m height
    assert fr.instance[v, u] == 2
    assert fr.depth[v, u] == pytest.approx(9.75, rel=1e-3)
    assert fr.instance[v, u + 8] == 1  # the bus beside it
    # the bus hides a pedestrian standing behind its far end instead
    hidden = agent(2, "person", 20.0, right=1.6)
    fr = renderer.render(FrameScene(EGO, [bus, hidden]))
    assert fr.visible_fraction[1] < 0.5


def test_painter_order_cases():
    from raist.sim.solids import painter_order

    def square(x, z, h=0.5):
        return np.array([[x - h, z - h], [x + h, z - h], [x + h, z + h], [x - h, z + h]])

    everywhere = np.array([[0, 0, 100, 100]] * 3, float)
    # three squares on one ray: farthest first, whatever the keys say
    feet = np.stack([square(0, 10), square(0, 30), square(0, 20)])
    assert painter_order(feet, everywhere, np.array([0.0, 0.0, 0.0])) == [1, 2, 0]
    # boxes apart on screen: only the keys decide
    apart = np.array([[0, 0, 10, 10], [20, 0, 30, 10], [40, 0, 50, 10]], float)
    assert painter_order(feet, apart, np.array([1.0, 3.0, 2.0])) == [1, 2, 0]
    # intersecting footprints (no strict order) still give every index once
    feet = np.stack([square(0, 10, 3), square(0.5, 10.5, 3), square(-0.5, 11, 3)])
    assert sorted(painter_order(feet, everywhere, np.array([5.0, 6.0, 7.0]))) == [0, 1, 2]
