"""Tests for rigwarp.limb_picks: the user's limb picks (ids or points) to end nodes."""

import pytest

from rigwarp.errors import InputError
from rigwarp.limb_picks import end_listing, resolve_limb_nodes
from tests.test_fit import _limbs, stick_figure


def test_resolve_limb_nodes_takes_points_and_ids():
    """Accept end-node ids and points, taking the nearest end node for a point."""
    geometric, tips = stick_figure()
    limbs = _limbs(tips)
    limbs["head"] = tuple(geometric.positions[tips["head"]] + 0.01)
    assert resolve_limb_nodes(geometric, limbs) == _limbs(tips)


def test_resolve_limb_nodes_gives_touching_points_their_own_end_nodes():
    """Two points nearest the same end node (clasped hands) get distinct end nodes, least total distance."""
    geometric, tips = stick_figure(clasped_hands=True)
    left, right = geometric.positions[tips["left_arm"]], geometric.positions[tips["right_arm"]]
    limbs = _limbs(tips)
    limbs["left_hand"] = tuple(left + 0.3 * (right - left))  # both points are nearest the left hand's end
    limbs["right_hand"] = tuple(left + 0.1 * (right - left))
    nodes = resolve_limb_nodes(geometric, limbs)
    # Least total distance: the point nearer the left end keeps it, the other takes the right end.
    assert (nodes["right_hand"], nodes["left_hand"]) == (tips["left_arm"], tips["right_arm"])


def test_resolve_limb_nodes_points_avoid_ids():
    """A point does not take an end node already named by id; it takes the nearest still free."""
    geometric, tips = stick_figure(clasped_hands=True)
    limbs = _limbs(tips)
    limbs["right_hand"] = tuple(geometric.positions[tips["left_arm"]])
    assert resolve_limb_nodes(geometric, limbs)["right_hand"] == tips["right_arm"]
    limbs["right_hand"] = tuple(geometric.positions[tips["head"]])  # the only free end is 0.7 away
    with pytest.raises(InputError, match=r"nearest end node still free \(\d+\) is 0.7"):
        resolve_limb_nodes(geometric, limbs)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda l: l.pop("head"), "missing for head"),
        (lambda l: l.update(left_hand=l["right_hand"]), "both got end node"),
        (lambda l: l.update(left_hand=1), "is not an end node"),
        (lambda l: l.update(left_hand=(5.0, 5.0, 5.0)), "nearest end node"),
        (lambda l: l.update(tail=3), "unknown limb name"),
        (lambda l: l.update(head="abc"), "end-node id or a point"),
    ],
)
def test_resolve_limb_nodes_rejects_bad_picks(change, message):
    """Reject missing, duplicate, non-end, far and unknown limb picks with a specific message."""
    geometric, tips = stick_figure()
    limbs = _limbs(tips)
    change(limbs)
    with pytest.raises(InputError, match=message):
        resolve_limb_nodes(geometric, limbs)


def test_resolve_limb_nodes_partial_resolves_only_the_given_tags():
    """With partial=True the tags given are resolved (ids and points) and nothing is required."""
    geometric, tips = stick_figure()
    picks = {"head": tips["head"], "left_foot": tuple(geometric.positions[tips["left_leg"]])}
    assert resolve_limb_nodes(geometric, picks, partial=True) == {"head": tips["head"], "left_foot": tips["left_leg"]}
    with pytest.raises(InputError, match="missing for left_hand"):
        resolve_limb_nodes(geometric, picks)


def test_end_listing_names_ids_and_positions():
    """Each end node appears as 'id at (x, y, z)'; past the limit the rest is counted."""
    geometric, _ = stick_figure()
    first = int(geometric.end_nodes[0])
    assert end_listing(geometric).startswith(f"{first} at (")
    assert end_listing(geometric, limit=1).endswith(f"{len(geometric.end_nodes) - 1} more")
