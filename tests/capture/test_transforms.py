"""The transform tree chains, inverts and interpolates T_parent_child edges the way tf does."""

from __future__ import annotations

import numpy as np
import pytest
from builders import rigid

from softprop_data.capture.transforms import TransformTree, matrix_from_quaternion
from softprop_data.errors import ConversionError
from softprop_data.records.messages import PoseMessage

T_WORLD_RIG = rigid(0.4, (100.0, -20.0, 600.0))
T_RIG_CAM0 = rigid(-1.1, (5.0, 7.5, -3.0))
T_RIG_CAM1 = rigid(2.3, (-40.0, 0.0, 12.0))


def rig_tree() -> TransformTree:
    tree = TransformTree()
    tree.add_static("world", "rig", T_WORLD_RIG)
    tree.add_static("rig", "cam0", T_RIG_CAM0)
    tree.add_static("rig", "cam1", T_RIG_CAM1)
    return tree


def test_a_chain_of_static_edges_composes_parent_to_child() -> None:
    tree = rig_tree()
    np.testing.assert_allclose(tree.lookup("world", "cam0"), T_WORLD_RIG @ T_RIG_CAM0, atol=1e-12)
    np.testing.assert_allclose(tree.lookup("rig", "rig"), np.eye(4))
    assert tree.frames == {"world", "rig", "cam0", "cam1"}


def test_edges_walked_from_child_to_parent_are_inverted() -> None:
    tree = rig_tree()
    np.testing.assert_allclose(tree.lookup("cam0", "world"), np.linalg.inv(T_WORLD_RIG @ T_RIG_CAM0), atol=1e-9)
    np.testing.assert_allclose(tree.lookup("cam0", "cam1"), np.linalg.inv(T_RIG_CAM0) @ T_RIG_CAM1, atol=1e-9)


def test_an_edge_given_child_first_joins_the_existing_one() -> None:
    tree = rig_tree()
    tree.add_static("cam0", "rig", np.linalg.inv(T_RIG_CAM0) @ rigid(0.0, (1.0, 0.0, 0.0)))
    np.testing.assert_allclose(tree.lookup("rig", "cam0"), rigid(0.0, (-1.0, 0.0, 0.0)) @ T_RIG_CAM0, atol=1e-9)


def test_a_moving_edge_is_interpolated_between_samples_and_held_outside_them() -> None:
    tree = rig_tree()
    tree.add("world", "body", rigid(0.0, (0.0, 0.0, 0.0)), 1_000)
    tree.add("world", "body", rigid(1.0, (10.0, 20.0, -30.0)), 2_000)
    np.testing.assert_allclose(tree.lookup("world", "body", 1_500), rigid(0.5, (5.0, 10.0, -15.0)), atol=1e-9)
    np.testing.assert_allclose(tree.lookup("world", "body", 2_000), rigid(1.0, (10.0, 20.0, -30.0)), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("world", "body", 0), np.eye(4), atol=1e-12)
    np.testing.assert_allclose(tree.lookup("world", "body", 9_000), rigid(1.0, (10.0, 20.0, -30.0)), atol=1e-12)
    expected = np.linalg.inv(T_WORLD_RIG @ T_RIG_CAM1) @ rigid(0.25, (2.5, 5.0, -7.5))
    np.testing.assert_allclose(tree.lookup("cam1", "body", 1_250), expected, atol=1e-9)


def test_samples_added_out_of_order_are_sorted_and_a_repeated_time_replaces() -> None:
    tree = TransformTree()
    tree.add("world", "body", rigid(0.0, (2.0, 0.0, 0.0)), 200)
    tree.add("world", "body", rigid(0.0, (9.0, 0.0, 0.0)), 0)
    tree.add("world", "body", rigid(0.0, (0.0, 0.0, 0.0)), 0)
    np.testing.assert_allclose(tree.lookup("world", "body", 100)[:3, 3], [1.0, 0.0, 0.0])


def test_pose_messages_add_static_or_timestamped_edges() -> None:
    tree = TransformTree()
    tree.add_pose(PoseMessage("/tf_static", 5, "world", "kinect0", T_WORLD_RIG), static=True)
    tree.add_poses([PoseMessage("/body", time, "world", "body", rigid(0.0, (time, 0.0, 0.0))) for time in (10, 20)])
    np.testing.assert_allclose(tree.lookup("kinect0", "body", 15), np.linalg.inv(T_WORLD_RIG) @ rigid(0.0, (15, 0, 0)))


def test_a_missing_chain_names_both_frames() -> None:
    tree = rig_tree()
    tree.add_static("table", "tag", np.eye(4))
    with pytest.raises(
        ConversionError, match=r"frame 'tag' to frame 'cam0'.*known frames: cam0, cam1, rig, table, tag, world\)"
    ):
        tree.lookup("cam0", "tag")
    with pytest.raises(ConversionError, match=r"frame 'nowhere' to frame 'world'"):
        tree.lookup("world", "nowhere")


def test_a_moving_edge_needs_a_time_and_cannot_also_be_static() -> None:
    tree = TransformTree()
    tree.add("world", "body", np.eye(4), 10)
    with pytest.raises(ConversionError, match=r"'world' to 'body' changes over time; give lookup a time_ns"):
        tree.lookup("world", "body")
    with pytest.raises(ConversionError, match=r"'world' and 'body' are linked both by a static and by a timestamped"):
        tree.add_static("body", "world", np.eye(4))


def test_malformed_matrices_are_refused_with_both_frames() -> None:
    with pytest.raises(ConversionError, match=r"from 'world' to 'cam' is not a finite 4x4 matrix \(shape \(3, 3\)\)"):
        TransformTree().add_static("world", "cam", np.eye(3))
    with pytest.raises(ConversionError, match=r"from frame 'cam' to itself"):
        TransformTree().add_static("cam", "cam", np.eye(4))


def test_quaternions_in_ros_order_become_rotation_matrices() -> None:
    half = np.sqrt(0.5)
    matrix = matrix_from_quaternion([0.0, 0.0, half, half], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(matrix, [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(matrix_from_quaternion([0.0, 0.0, 2.0, 2.0])[:3, :3], matrix[:3, :3], atol=1e-12)
