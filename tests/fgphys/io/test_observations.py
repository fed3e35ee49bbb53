import numpy as np
import pytest

from fgphys.errors import InputError
from fgphys.io.observations import parse_observations, read_observations


def test_reads_candidates_gaps_and_scores():
    text = "t,x,y,score\n0.0,1,2,0.5\n0.0,3,4,1\n0.1,,,\n0.2,5,6,\n"
    obs = parse_observations(text, 2, "obs.csv")
    assert obs.p_world.shape == (4, 2)
    assert np.isnan(obs.p_world[2]).all()
    np.testing.assert_allclose(obs.score, [0.5, 1.0, 1.0, 1.0])
    times, row_time = obs.times()
    np.testing.assert_allclose(times, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(row_time, [0, 0, 1, 2])


@pytest.mark.parametrize("text, message", [
    ("", "empty file"),
    ("t,x,y\n", "no data rows"),
    ("t,x\n0,1\n", "obs.csv:1: missing column 'y'"),
    ("t,x,y\n0,1,abc\n", "obs.csv:2: column 'y': 'abc' is not a number"),
    ("t,x,y\n0,1,2\n0,1,nan\n", "obs.csv:3: column 'y': 'nan' is not a finite number"),
    ("t,x,y\n0,1,inf\n", "not a finite number"),
    ("t,x,y\n1,1,2\n0.5,1,2\n", "obs.csv:3: column 't'.*backwards"),
    ("t,x,y,score\n0,1,2,1.5\n", "outside \\(0, 1\\]"),
    ("t,x,y,score\n0,1,2,0\n", "outside \\(0, 1\\]"),
    ("t,x,y\n0,,\n", "nothing was observed"),
    ("t,x,y\n0,1,\n", "column 'y' is empty"),
    ("t,x,y\n0,1,2,3\n", "4 fields"),
    ("t,x,y,w\n0,1,2,3\n", "unknown column 'w'"),
    ("t,x,y,z\n0,1,2,3\n", "column 'z' in a 2D scene"),
])
def test_bad_rows_name_file_line_and_column(text, message):
    with pytest.raises(InputError, match=message):
        parse_observations(text, 2, "obs.csv")


def test_binary_and_missing_files(tmp_path):
    junk = tmp_path / "junk.csv"
    junk.write_bytes(b"\x00\x01\x02\xff")
    with pytest.raises(InputError, match="binary"):
        read_observations(junk, 3)
    with pytest.raises(InputError, match="no such file"):
        read_observations(tmp_path / "none.csv", 3)


def test_reads_poses_normalised_with_gaps():
    text = ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,2,0,0,0\n0.1,,,,,,,\n"
            "0.2,1,2,3,0.5,0.5,-0.5,0.5\n0.3,1,2,3,-1,1,0,0\n")
    obs = parse_observations(text, 3, "obs.csv")
    assert obs.q_world.shape == (4, 4)
    np.testing.assert_allclose(obs.q_world[0], [1, 0, 0, 0])  # normalised
    assert np.isnan(obs.q_world[1]).all()
    np.testing.assert_allclose(obs.q_world[3], np.array([-1, 1, 0, 0]) / np.sqrt(2))
    assert parse_observations("t,x,y,z\n0,1,2,3\n", 3).q_world is None


@pytest.mark.parametrize("text, message", [
    ("t,x,y,z,qw,qx,qy\n0,1,2,3,1,0,0\n", "obs.csv:1: orientation needs all of qw,qx,qy,qz; missing qz"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,0,0,0,0\n", "obs.csv:2: quaternion .* zero norm"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1e-12,0,0,0\n", "obs.csv:2: quaternion .* zero norm"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,nan,0,0,1\n", "obs.csv:2: column 'qw': 'nan' is not a finite"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,,0\n", "obs.csv:2: column 'qy' is empty"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,,,,\n", "obs.csv:2: column 'qw' is empty"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,0\n0.1,,,,1,0,0,0\n", "obs.csv:3: orientation given but the position is empty"),
    ("t,x,y,z,qw,qx,qy,qz\n0,1,2,3,1,0,0,abc\n", "obs.csv:2: column 'qz': 'abc' is not a number"),
])
def test_bad_quaternions_name_file_line_and_column(text, message):
    with pytest.raises(InputError, match=message):
        parse_observations(text, 3, "obs.csv")


def test_orientation_needs_a_3d_scene():
    with pytest.raises(InputError, match="3D scene"):
        parse_observations("t,x,y,qw,qx,qy,qz\n0,1,2,1,0,0,0\n", 2, "obs.csv")


def test_pixel_rows_with_their_cameras():
    text = "t,u,v,camera,score\n0.0,100,200,side,1\n0.013,300.5,400,back,0.5\n0.04,,,,\n"
    obs = parse_observations(text, 3, "obs.csv", ("side", "back"))
    assert obs.pixels and obs.p_world is None
    np.testing.assert_allclose(obs.uv_px[:2], [[100, 200], [300.5, 400]])
    assert np.isnan(obs.uv_px[2]).all()
    np.testing.assert_array_equal(obs.camera[:2], [0, 1])
    np.testing.assert_allclose(obs.score, [1.0, 0.5, 1.0])
    one = parse_observations("t,u,v\n0,1,2\n0.04,3,4\n", 3, "obs.csv", (None,))
    np.testing.assert_array_equal(one.camera, [0, 0])


@pytest.mark.parametrize("text, cameras, message", [
    ("t,x,y,z\n0,1,2,3\n", (None,), "missing columns 'u', 'v'"),
    ("t,u\n0,1\n", (None,), "missing column 'v'"),
    ("t,u,v,w\n0,1,2,3\n", (None,), "unknown column 'w' for pixel observations"),
    ("t,u,v,camera\n0,1,2,top\n", ("side", "back"), "obs.csv:2: column 'camera': 'top' is not"),
    ("t,u,v\n0,1,2\n", ("side", "back"), "obs.csv:2: column 'camera' is empty"),
    ("t,u,v\n0,1,nan\n", (None,), "obs.csv:2: column 'v': 'nan' is not a finite number"),
    ("t,u,v\n0,1,\n", (None,), "column 'v' is empty"),
])
def test_bad_pixel_observations_name_the_line(text, cameras, message):
    with pytest.raises(InputError, match=message):
        parse_observations(text, 3, "obs.csv", cameras)


def test_pixels_need_a_pinhole_camera():
    with pytest.raises(InputError, match="columns u,v are pixels"):
        parse_observations("t,u,v\n0,1,2\n", 3, "obs.csv")
