"""`dice predict --bag` against independent readers: the mcap package reads the new
bag, finds every message of the old one byte for byte, and mcap-ros2-support decodes
the new topic, whose twist covariances are dice predict's CSV of the same frames over
the step's Δt², in ROS's order, computed here with numpy. The input bag is the
fixture the rosbags library wrote (data-fixtures/ros2-bag)."""

import csv
import io
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from conftest import FIXTURES, dice as dice_cli, dice_binary, read_predict_csv, tiny_config

BAG = FIXTURES / "ros2-bag" / "bag"
TOPICS = ["--image-topic", "/camera/image_raw", "--odometry-topic", "/odom"]


def messages(path):
    """Every message of the bag at `path` as (topic, log_time, publish_time, sequence, data)."""
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.publish_time, m.sequence, bytes(m.data))
                for _, c, m in make_reader(f).iter_messages()]


def decoded(path, topic):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [(m.log_time, d) for _, _, m, d in reader.iter_decoded_messages(topics=[topic])]


def stamp(msg):
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


@pytest.fixture(scope="module")
def tum_run(tmp_path_factory):
    """A tiny planar run (p = 3) trained on the TUM slice."""
    tmp = tmp_path_factory.mktemp("tum")
    run = tmp / "run"
    dice_cli("train", "--config", tiny_config(tmp), "--data", FIXTURES / "tum-fr1-xyz-37", "--out", run)
    return run


@pytest.fixture(scope="module")
def tum_sequence_run(tmp_path_factory):
    """The same with the sequence model (network.carry_over)."""
    tmp = tmp_path_factory.mktemp("tum-sequence")
    run = tmp / "run"
    dice_cli("train", "--config", tiny_config(tmp, carry_over=True), "--data", FIXTURES / "tum-fr1-xyz-37", "--out", run)
    return run


def marginals(text, r):
    """A sequence model's marginal covariances along the frames, P_k = A_k P_{k−1} A_kᵀ + R_k
    (P_0 = R_0), from predict's CSV `text` (its a_j_k columns) and covariances `r`."""
    rows = list(csv.DictReader(io.StringIO(text)))
    a = np.array([[[float(row[f"a_{j}_{k}"]) for k in range(3)] for j in range(3)] for row in rows])
    out = [r[0]]
    for k in range(1, len(r)):
        out.append(a[k] @ out[-1] @ a[k].T + r[k])
    return np.array(out)


@pytest.mark.parametrize("sequence_model", [False, True])
def test_the_new_bag_holds_the_old_and_each_steps_covariance_in_the_twist(request, sequence_model, tmp_path):
    """A sequence model's twist covariance is its marginal along the frames, which a consumer
    that takes each step's error as independent needs."""
    tum_run = request.getfixturevalue("tum_sequence_run" if sequence_model else "tum_run")
    out = tmp_path / "out.mcap"
    dice_cli("predict", "--model", tum_run, "--bag", BAG, *TOPICS, "-o", out)
    # Every message of the input, byte for byte, with its times and sequence number.
    old, new = messages(BAG / "bag.mcap"), messages(out)
    assert sorted(old) == sorted(m for m in new if m[0] != "/odom/dice")
    # The frames as `dice labels` writes them, and dice predict's CSV of them.
    labelled = tmp_path / "labelled"
    truth = ["--groundtruth-topic", "/truth", "--estimate-topic", "/odom", "--image-topic", "/camera/image_raw"]
    dice_cli("labels", "--data", BAG, *truth, "-o", labelled / "labels.csv")
    text = dice_cli("predict", "--model", tum_run, labelled / "frames")
    names, r, _ = read_predict_csv(text, 3)
    assert names == [f"{k:06}.png" for k in range(len(names))]
    if sequence_model:
        r = marginals(text, r)
    # Each odometry message ends the step from the frame before its own (nearest stamps).
    frames = [stamp(m) for _, m in decoded(BAG / "bag.mcap", "/camera/image_raw")]
    odometry = decoded(BAG / "bag.mcap", "/odom")
    added = decoded(out, "/odom/dice")
    assert len(added) == len(odometry) - 1, "every message but the first ends a step"
    by_time = {t: m for t, m in odometry}
    for (t, msg), (t_prev, prev) in zip(added, [(t, m) for t, m in odometry][: len(added)]):
        original = by_time[t]
        k = int(np.argmin([abs(f - stamp(original)) for f in frames]))
        dt = stamp(original) - stamp(prev)
        want = np.diag([1e6] * 6)
        index = [0, 1, 5]  # x, y and rotation about z of ROS's (x, y, z, rx, ry, rz)
        want[np.ix_(index, index)] = r[k] / dt**2
        got = np.array(msg.twist.covariance).reshape(6, 6)
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=0)
        # The rest of the message is the odometry's own.
        assert (stamp(msg), msg.child_frame_id, list(msg.pose.covariance)) == (
            stamp(original), original.child_frame_id, list(original.pose.covariance))
        position = lambda m: (m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z)
        assert position(msg) == position(original)


def fails(*args):
    out = subprocess.run([str(dice_binary()), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 1, out.stderr
    return out.stderr


def test_bad_topics_and_outputs_are_refused_before_anything_is_written(tum_run, tmp_path):
    out = tmp_path / "out.mcap"
    base = ["predict", "--model", tum_run, "--bag", BAG, "-o", out]
    err = fails(*base, "--image-topic", "/camera/image_raw", "--odometry-topic", "/missing")
    assert "no odometry topic `/missing`" in err and "/odom (nav_msgs/msg/Odometry, 17 messages)" in err
    err = fails(*base, "--image-topic", "/camera/image_raw", "--odometry-topic", "/truth")
    assert "is of type geometry_msgs/msg/PoseStamped, not one of nav_msgs/msg/Odometry" in err
    err = fails(*base, *TOPICS, "--max-time-difference", "0.0001")
    assert "none of the 17 messages of /odom ends a step" in err
    assert not out.exists()
    err = fails("predict", "--model", tum_run, "--bag", BAG, *TOPICS, "-o", BAG / "bag.mcap")
    assert "which the command reads" in err  # the bag it reads
    err = fails("predict", "--model", tum_run, "--bag", BAG / "bag.mcap", *TOPICS, "-o", BAG / "second.mcap")
    assert "inside its folder" in err  # a rosbag2 folder holds one .mcap
    err = fails(*base, *TOPICS, "--dice-topic", "/truth")
    assert "the bag has that topic already" in err
    err = fails(*base, *TOPICS, "--dice-topic", "/odom dice")
    assert "not a ROS 2 topic name" in err
    assert not out.exists() and not (BAG / "second.mcap").exists()
    # A bag is written with seeks: a device (or a pipe) is refused before any work.
    err = fails("predict", "--model", tum_run, "--bag", BAG, *TOPICS, "-o", "/dev/full")
    assert "-o /dev/full: not a regular file" in err, err
