"""Proposing the head, hand and foot end nodes of a geometric skeleton automatically.

The paper leaves the limb picks to the user; this module proposes them from the tree's structure and
the body's thickness, never from the pose or the mesh's orientation, and says how sure it is.

How, in the order :func:`propose_limbs` runs it:

1. **Terminal clusters.** Rooted at the tree's centre (the node nearest to every end), every end is
   walked up while the subtree below stays shorter than :data:`_CLUSTER_SHARE` of the tree's
   diameter (hand-to-foot path). Ends that reach the same top form one cluster: the fingers of a
   hand, the toes and heel spur of a foot, the nose and crown of a head. Each cluster counts as one
   candidate limb, represented by its end farthest (straight-line) from a point up the limb: the
   middle finger, the toe, the crown. The others are the cluster's *spurs*.
2. **Structural score of every assignment.** For each choice of a head, an unordered pair of hands
   and an unordered pair of feet among the candidates (the :data:`_MAX_CANDIDATES` with the longest
   own branches: from the end up to where a longer branch joins, so a limb keeps its whole length
   and a fold of a skirt its few voxels; plus the thickest-tipped, for a short head),
   the hip is the tree median of the feet and the head, the chest the higher of the two points where
   the hands' paths join the hip -> head path (an arm resting on the body may be rerouted through the
   contact and join lower, down to the hip; a leg taken for an arm joins at the hip, leaving no spine),
   and each arm is measured from its own join. Where the mesh's surface graph is given
   (:class:`~rigwarp.surface_distance.SurfaceDistance`: :func:`rigwarp.pipeline.extract_labelled`
   always gives it) and the five ends lie on one connected surface, the chains are instead fitted to
   the ten surface path lengths between the ends (least squares of a two-hub body: feet from the hip,
   head and hands from the chest), because a contact that the solid fuses is no shortcut along the
   skin. An energy (a sum of squared, roughly one-sigma terms)
   adds: chain lengths (spine, head, arms, legs) against the logic skeleton's proportions up to one
   scale; left-right length symmetry of arms (loose) and of legs; legs thicker than arms; a head thicker than
   the hands and feet; candidates left out with a long branch of their own (a tail, a second body);
   and the two arms leaving the spine at about one place (a tail or a leg taken for a hand leaves at
   the hip). Probabilities are ``exp(-energy / 2)`` normalised over all assignments; a label's
   confidence is its marginal probability, counting candidates on the same limb together (ears and
   snout), scaled down where even the best assignment fits badly.
3. **The head's end.** Candidates left out whose branch leaves the chest -> head path within one head
   length of the head's end are parts of the head (face stubs, ears, a crown split off at the neck
   where the skeleton of a head breaks up); of all their ends the one farthest from the hip (the
   crown, else the highest face stub) is the head label.
4. **Contacts.** A hand or foot whose end lies within :data:`_CONTACT_SHARE` of the diameter of
   another part's surface has its confidence scaled by :data:`_CONTACT_FACTOR` where the contact
   leaves doubt: cutting the contact loop may have merged two limbs' ends (a hand on the face,
   clasped hands: the end touches another limb's end region) or rerouted the limb (the hand hanging
   from the hip, the elbow left as an end: then its pair's lengths fit worse than one sigma).
5. **Left and right.** The hands' (feet's) lateral axis is taken near the chest (hip), where the
   limbs leave the trunk. With the up direction ``u`` (hip -> chest) and the front ``f``, a limb is
   the left one when it lies on the side of ``u x f`` (a character facing +Z with Y up has its left
   at +X). The front comes from three cues, each a vector orthogonal to ``u``: the feet (the toe
   sticks out forward from the shin), the face (a nose or snout spur of the head cluster points
   forward) and the knees (a bent knee points forward of the hip-ankle line). The cue contributing
   most names :attr:`LimbProposal.front_cue`; the side confidence grows with the agreed cue strength.

Conventions: node ids are rows of the :class:`~rigwarp.types.GeometricSkeleton` arrays; directions are
unit vectors in mesh coordinates.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError, SkeletonError
from .limb_picks import end_listing, resolve_limb_nodes
from .limb_tags import LIMBS, find_limb_joints
from .polyline import arc_lengths, at_arc_length, polyline_length
from .surface_distance import SurfaceDistance
from .types import GeometricSkeleton, LogicSkeleton

__all__ = [
    "DEFAULT_THRESHOLD",
    "NOT_HUMAN_ENERGY",
    "LimbLabelError",
    "LimbProposal",
    "NotHumanError",
    "TooFewLimbsError",
    "auto_limbs",
    "format_limbs_line",
    "low_confidence_message",
    "not_human_message",
    "propose_limbs",
]

DEFAULT_THRESHOLD = 0.8
"""Below this confidence for any label, :func:`auto_limbs` stops and asks for ``--limbs``."""

FRONT_CUES = ("feet", "face", "knees", "none")

# Ends whose subtree below a common node is shorter than this share of the tree diameter form one cluster.
_CLUSTER_SHARE = 0.1
# Only this many candidates (by own branch length, plus the most head-like ones) enter the assignment search.
_MAX_CANDIDATES = 11
# Beside them, this many of the thickest-tipped candidates (the head is the shortest limb).
_HEADLIKE_CANDIDATES = 3
# Chain lengths as shares of the body height when no logic skeleton is given (measured on human meshes).
_DEFAULT_PROPORTIONS = {"spine": 0.19, "head": 0.2, "arm": 0.47, "leg": 0.63}
_LENGTH_SIGMA = {"spine": 0.6, "head": 0.4, "arm": 0.22, "leg": 0.22}
_SYMMETRY_SIGMA = 0.08  # log length ratio of the two legs
_ARM_SYMMETRY_SIGMA = 0.2  # of the two arms: an arm on the body may be rerouted through the contact
_LEG_ARM_THICKNESS = 1.1  # legs at least this much thicker than arms along the limb, else penalised
_HEAD_TIP_THICKNESS = 1.4  # the head's tip region at least this much thicker than hands' and feet's
_THICKNESS_SIGMA = 0.12
# Share of a candidate's branch (end -> tree centre) over which its limb thickness is the median: a
# span relative to the branch compares like with like (shin-thigh against forearm-upper arm) whatever
# the limbs' lengths, where a fixed distance from the tip compares different parts of long and short
# limbs. Chosen on that principle, not tuned: on the posed cases of seeds 1 and 2 (250 cases) it gave
# 229 labellings all right against 228 with the fixed distance, the same rig rate and no more
# confident wrong labels; (0.4, 0.7) was worse (199 rigged right against 209), so the span stays at
# the old one's position for a half-diameter branch.
_LIMB_SPAN = (0.1 / 0.5, 0.3 / 0.5)
_UNEXPLAINED_FREE = 0.12  # branches left out that are shorter than this share of the diameter cost nothing
_UNEXPLAINED_SIGMA = 0.08
# Spread [share of the diameter] of the two arms' join points on the spine that costs one unit.
_JOIN_SPREAD = 0.06
# Bodies fit with energies of about 0-5; above this the best assignment itself is doubtful and every
# confidence is scaled by exp(-(energy - _FIT_ENERGY_FREE) / _FIT_ENERGY_SCALE).
_FIT_ENERGY_FREE = 8.0
_FIT_ENERGY_SCALE = 4.0
# Two candidates are the same limb (ears and snout, a loop cut in two) where their routes to the hub
# share this much of the shorter route.
_SAME_LIMB_SHARE = 0.3
# A hand or foot whose end comes closer than this share of the diameter to another part's surface
# touches it; its confidence is multiplied by _CONTACT_FACTOR where the contact leaves doubt: at
# another limb's end region (within _CONTACT_END_SHARE of the diameter of a head, hand or foot end),
# where which end is which is unsure (a hand on the face, clasped hands, crossed feet), or where one
# of the pair's length terms (each squared in sigmas) exceeds _CONTACT_DOUBT, one sigma: the sign
# that the contact rerouted the limb. The end region is the cluster scale (_CLUSTER_SHARE), within
# which ends count as one limb's end; neither value was tuned. A hand resting on the hip or thigh with arms
# of the right lengths is not doubted: on the broad benchmark (seed 1, 450 cases, finer grids where
# unsure) that turned 10 right stops into right rigs for 2 more wrong ones, where dropping the factor
# altogether had cost 6 confident wrong labels for 15 right ones.
_CONTACT_SHARE = 0.0125
_CONTACT_FACTOR = 0.7
_CONTACT_END_SHARE = _CLUSTER_SHARE
_CONTACT_DOUBT = 1.0
# Side confidence: 0.5 with no front cue, rising to 1 as the agreed cue strength grows past this.
_SIDE_STRENGTH_SCALE = 0.08
_CUE_WEIGHTS = {"feet": 1.0, "face": 0.8, "knees": 0.6}
# The body-plan energy (the length, left-out-branch and head-thickness terms of the best assignment,
# with human proportions whatever the skeleton) above which the ends do not form a human body. On the
# benchmark's 250 posed cases of five human characters (seeds 1 and 2; rest, hard and mocap poses) its
# least value over the voxel sizes :func:`rigwarp.pipeline.extract_labelled` tries stays at or below
# 10.6 (99th percentile 9.7), the statue on its pedestal gives 12.9 and the armadillo 3.9, the Fox (a
# quadruped with a tail) 16.1 at its best size and 21.8 at 0.65%. At one voxel size alone a human whose
# arms merge with the body reaches 28, so the test is made over every size tried. The limit sits in
# the gap; only one non-human mesh was measured, so it is a first guess to check on more of them.
NOT_HUMAN_ENERGY = 14.0
_BODY_PLAN_TERMS = ("length_", "unexplained", "head_thickness")


@dataclass(frozen=True)
class LimbProposal:
    """Proposed limb end nodes with their confidence.

    Attributes:
        labels: Limb tag (one of :data:`rigwarp.limb_tags.LIMBS`) -> end-node id.
        confidence: Tag -> probability 0..1 that the label is right (fixed labels get 1).
        runner_up: Tag -> the second most likely end node for that tag, or ``None``.
        front_cue: Which cue decided left from right: ``"feet"``, ``"face"``, ``"knees"`` or ``"none"``.
        front: Estimated front direction of the body, unit, shape (3,), mesh coordinates.
        up: Body up direction (hip node -> chest node), unit, shape (3,), mesh coordinates.
        hip_node: Geometric node where the legs meet (tree median of the feet and the head).
        chest_node: Geometric node where the arms meet the hip -> head path.
        cue_strengths: Signed strength of every front cue along ``front`` (0 where absent).
        fit_energy: Energy of the chosen assignment (about 0-5 for a body; see the module docstring).
        end_nodes: Every end node of the skeleton, ascending (for messages).
        body_energy: The chosen assignment's body-plan energy with human proportions (chain lengths,
            long branches left out, a head thinner than the hands); above :data:`NOT_HUMAN_ENERGY`
            the ends do not form a head, two arms and two legs.
        energy_terms: The chosen assignment's energy terms (name -> value), for messages.
        alternative: The likeliest other labelling (the least confident label's runner-up swapped
            in), or ``None``.
    """

    labels: dict[str, int]
    confidence: dict[str, float]
    runner_up: dict[str, int | None]
    front_cue: str
    front: np.ndarray
    up: np.ndarray
    hip_node: int = -1
    chest_node: int = -1
    cue_strengths: dict[str, float] = field(default_factory=dict)
    fit_energy: float = 0.0
    end_nodes: tuple[int, ...] = ()
    body_energy: float = 0.0
    energy_terms: dict[str, float] = field(default_factory=dict)
    alternative: dict[str, int] | None = None

    def confident(self, threshold: float = DEFAULT_THRESHOLD) -> bool:
        """Whether every label's confidence reaches ``threshold``."""
        return all(self.confidence[tag] >= threshold for tag in LIMBS)

    def least_confident(self) -> str:
        """The tag with the lowest confidence."""
        return min(LIMBS, key=lambda tag: self.confidence[tag])

    @property
    def looks_human(self) -> bool:
        """Whether the ends form a human body plan (:attr:`body_energy` <= :data:`NOT_HUMAN_ENERGY`)."""
        return self.body_energy <= NOT_HUMAN_ENERGY


class LimbLabelError(SkeletonError):
    """The automatic limb labels are not sure enough to rig with; :attr:`proposal` holds them.

    The message lists the end nodes, the proposal with its confidences, and the ``--limbs`` line
    to complete (filled with the proposal); :attr:`geometric` is the skeleton it labels, where known.
    """

    def __init__(self, message: str, proposal: LimbProposal, geometric: GeometricSkeleton | None = None):
        super().__init__(message)
        self.proposal = proposal
        self.geometric = geometric


class TooFewLimbsError(SkeletonError):
    """The skeleton has five ends or more, but they form fewer than five separate limbs (fingers of one
    hand are one limb); a finer grid may part limbs that touch."""


class NotHumanError(LimbLabelError):
    """The ends do not form a human body plan (a quadruped, a prop); the message has no ``--limbs`` line."""


def format_limbs_line(labels: Mapping[str, int]) -> str:
    """The ``--limbs head=ID left_hand=ID ...`` command-line fragment for ``labels``."""
    return "--limbs " + " ".join(f"{tag}={int(labels[tag])}" for tag in LIMBS if tag in labels)


def propose_limbs(
    geometric: GeometricSkeleton,
    *,
    logic: LogicSkeleton | None = None,
    fixed: Mapping[str, int | Sequence[float] | np.ndarray] | None = None,
    limb_joints: Mapping[str, str] | None = None,
    surface: SurfaceDistance | None = None,
) -> LimbProposal:
    """Propose head, hand and foot end nodes of a geometric skeleton (see the module docstring).

    Args:
        geometric: The mesh's geometric skeleton.
        logic: The logic skeleton that will be fitted; its chain proportions (spine, head, arm,
            leg) steer the length terms. ``None`` uses human proportions.
        fixed: Labels the user already chose, by tag: an end-node id, or a point [mesh units]
            (resolved by :func:`rigwarp.limb_picks.resolve_limb_nodes`). They are kept as given,
            with confidence 1.
        limb_joints: Tag -> joint name overrides for finding the logic skeleton's limbs (as for
            :func:`rigwarp.limb_tags.find_limb_joints`). Where its limbs cannot be found by name,
            human proportions are used.
        surface: The mesh's surface graph; where given, chain lengths are measured along the surface
            between the candidate ends (a contact is no shortcut there), else along the tree.

    Returns:
        The proposal (all five labels).

    Raises:
        InputError: If ``fixed`` names an unknown tag, a node that is not an end node, a bad point,
            or one end node for two tags.
        SkeletonError: If the skeleton has fewer than five end nodes (:class:`TooFewLimbsError`: its
            ends form fewer than five separate limbs).
    """
    ends = geometric.end_nodes
    fixed_nodes = resolve_limb_nodes(geometric, fixed, partial=True) if fixed else {}
    if len(ends) < len(LIMBS):
        raise SkeletonError(
            f"the geometric skeleton has {len(ends)} end node(s); a body needs at least five (head, two hands, "
            "two feet). Try a smaller --voxel-size so thin limbs survive, or check that the mesh is one closed body"
        )
    tree = _Tree(geometric)
    clusters = _clusters(tree)
    candidates = _candidates(tree, clusters, fixed_nodes)
    if len(candidates) < len(LIMBS):
        raise TooFewLimbsError(
            f"the geometric skeleton's {len(ends)} end nodes form only {len(candidates)} separate limb(s) "
            f"(ends whose branches meet within {_CLUSTER_SHARE:.0%} of the body's length are one limb, as "
            "fingers are); a body needs five (head, two hands, two feet). Try a smaller --voxel-size so "
            "touching limbs separate, or give all five with --limbs"
        )
    proportions = _proportions(logic, limb_joints)
    search = _Search(tree, candidates, proportions, fixed_nodes, surface)
    return search.proposal()


def auto_limbs(
    geometric: GeometricSkeleton,
    *,
    logic: LogicSkeleton | None = None,
    fixed: Mapping[str, int | Sequence[float] | np.ndarray] | None = None,
    threshold: float = DEFAULT_THRESHOLD,
    limb_joints: Mapping[str, str] | None = None,
    surface: SurfaceDistance | None = None,
) -> dict[str, int]:
    """Limb end nodes proposed by :func:`propose_limbs`, only where every label is confident.

    Args:
        geometric, logic, fixed, limb_joints, surface: As for :func:`propose_limbs`.
        threshold: Smallest confidence (0..1) accepted for every label.

    Returns:
        Tag -> end-node id for all five limbs.

    Raises:
        LimbLabelError: If some label's confidence is below ``threshold``; it carries the proposal,
            and its message lists the end nodes and the ``--limbs`` line to complete.
        InputError, SkeletonError: As for :func:`propose_limbs`.
    """
    if not 0.0 <= float(threshold) <= 1.0:
        raise InputError(f"the limb confidence threshold must be in [0, 1], got {threshold}")
    proposal = propose_limbs(geometric, logic=logic, fixed=fixed, limb_joints=limb_joints, surface=surface)
    if not proposal.confident(threshold):
        if not proposal.looks_human:
            raise NotHumanError(not_human_message(proposal), proposal, geometric)
        raise LimbLabelError(low_confidence_message(geometric, proposal, threshold), proposal, geometric)
    return dict(proposal.labels)


# --------------------------------------------------------------------------------------------------
# The tree
# --------------------------------------------------------------------------------------------------


class _Tree:
    """Distances, paths and thickness of a geometric skeleton, with a few cached single-source runs."""

    def __init__(self, geometric: GeometricSkeleton):
        # scipy is imported here, not with the module: `rigwarp pick`'s page process unpickles a
        # LimbProposal and never builds a graph, and importing scipy.sparse costs it ~0.4 s.
        from scipy.sparse import coo_matrix

        self.g = geometric
        n = geometric.node_count
        child = np.flatnonzero(geometric.parents >= 0)
        parent = geometric.parents[child]
        step = np.linalg.norm(geometric.positions[child] - geometric.positions[parent], axis=1)
        # csgraph drops explicit zeros; keep coincident nodes joined by a negligible length.
        step = np.maximum(step, 1e-9 * max(geometric.voxel_length, 1e-12))
        self.graph = coo_matrix((np.concatenate([step, step]), (np.r_[child, parent], np.r_[parent, child])), (n, n))
        self.graph = self.graph.tocsr()
        self._dist: dict[int, np.ndarray] = {}
        self._pred: dict[int, np.ndarray] = {}
        self._height: np.ndarray | None = None
        self.ends = geometric.end_nodes
        self.end_distances = self.distances_from(self.ends)
        self.diameter = float(self.end_distances[:, self.ends].max()) if len(self.ends) else 0.0
        # The centre: the node whose farthest end is nearest.
        self.center = int(np.argmin(self.end_distances.max(axis=0)))

    def distances_from(self, sources: np.ndarray) -> np.ndarray:
        """Path lengths [mesh units] from each source to every node, shape (len(sources), N)."""
        sources = [int(s) for s in np.atleast_1d(sources)]
        missing = [s for s in sources if s not in self._dist]
        if missing:
            from scipy.sparse.csgraph import dijkstra

            dist, pred = dijkstra(self.graph, directed=False, indices=missing, return_predecessors=True)
            for s, d, p in zip(missing, dist, pred, strict=True):
                self._dist[s], self._pred[s] = d, p
        return np.stack([self._dist[s] for s in sources]) if sources else np.zeros((0, self.g.node_count))

    def path(self, source: int, target: int) -> np.ndarray:
        """Node ids from ``source`` to ``target`` (both included), int64."""
        self.distances_from(np.array([target]))
        pred = self._pred[int(target)]
        nodes = [int(source)]
        while nodes[-1] != target:
            nodes.append(int(pred[nodes[-1]]))
        return np.array(nodes, dtype=np.int64)

    def own_branch_lengths(self) -> dict[int, float]:
        """Each end's own branch [mesh units]: the path from the end up (towards the centre) to where a
        longer branch joins it.

        Rooted at the centre, a limb's end keeps its whole limb (a hand: up to the shoulder, where the
        longer spine joins), while a fold of a skirt or a strap keeps only its few voxels to the limb
        or trunk it sits on; its distance to the centre, by contrast, is as long as the limb's.
        """
        dist = self.distances_from(np.array([self.center]))[0]
        pred = self._pred[self.center]
        height = self.heights()
        tolerance = 1e-9 * max(self.diameter, 1e-12)
        out = {}
        for e in self.ends:
            node = int(e)
            while pred[node] >= 0:
                parent = int(pred[node])
                joined = height[parent] > height[node] + dist[node] - dist[parent] + tolerance
                node = parent
                if joined:  # a longer branch joins here: this end's own branch ends at it
                    break
            out[int(e)] = float(dist[e] - dist[node])
        return out

    def heights(self) -> np.ndarray:
        """Longest path [mesh units] from each node down to an end of its subtree (rooted at the centre), (N,)."""
        if self._height is None:
            dist = self.distances_from(np.array([self.center]))[0]
            pred = self._pred[self.center]
            height = np.zeros(self.g.node_count)
            for n in np.argsort(-dist):
                p = pred[n]
                if p >= 0:
                    height[p] = max(height[p], height[n] + dist[n] - dist[p])
            self._height = height
        return self._height

    def arc(self, nodes: np.ndarray) -> np.ndarray:
        """Cumulative arc length [mesh units] along ``nodes``, starting at 0."""
        return arc_lengths(self.g.positions[nodes])

    def point_at(self, nodes: np.ndarray, distance: float) -> np.ndarray:
        """Point [mesh units] at arc length ``distance`` along ``nodes`` (clamped to its ends)."""
        return at_arc_length(self.g.positions[nodes], self.arc(nodes), distance)


@dataclass
class _Cluster:
    top: int
    ends: list[int]


def _clusters(tree: _Tree) -> list[_Cluster]:
    """Group ends whose common subtree (rooted at the tree centre) is short: fingers, toes, nose and crown."""
    height = tree.heights()  # longest path down to an end of the subtree below each node
    pred = tree._pred[tree.center]
    limit = _CLUSTER_SHARE * tree.diameter
    tops: dict[int, list[int]] = {}
    for e in tree.ends:
        node = int(e)
        while pred[node] >= 0 and height[pred[node]] < limit:
            node = int(pred[node])
        tops.setdefault(node, []).append(int(e))
    return [_Cluster(top, sorted(members)) for top, members in sorted(tops.items())]


@dataclass
class _Candidate:
    """One candidate limb: a cluster of ends and the features that do not depend on the assignment."""

    cluster: _Cluster
    end: int  # representative end node
    spurs: list[int]  # the cluster's other ends
    branch: float  # path length from the end to the tree centre [mesh units]
    tip_thickness: float  # thickest node within the tip region [mesh units]
    limb_thickness: float  # median thickness along the limb past the tip [mesh units]


def _candidates(tree: _Tree, clusters: list[_Cluster], fixed: dict[str, int]) -> list[_Candidate]:
    g = tree.g
    dist = tree.distances_from(np.array([tree.center]))[0]
    pred = tree._pred[tree.center]
    limit = _CLUSTER_SHARE * tree.diameter
    fixed_ends = set(fixed.values())
    out = []
    for cluster in clusters:
        anchor = cluster.top
        while pred[anchor] >= 0 and dist[cluster.top] - dist[anchor] < limit:
            anchor = int(pred[anchor])
        pinned = [e for e in cluster.ends if e in fixed_ends]
        if pinned:
            rep = pinned[0]
        else:
            reach = np.linalg.norm(g.positions[cluster.ends] - g.positions[anchor], axis=1) + 0.25 * dist[cluster.ends]
            rep = cluster.ends[int(np.argmax(reach))]
        nodes = tree.path(rep, tree.center)
        s = tree.arc(nodes)
        thick = g.thickness[nodes]
        tip = thick[s <= 0.08 * tree.diameter]
        along = thick[(s >= _LIMB_SPAN[0] * s[-1]) & (s <= _LIMB_SPAN[1] * s[-1])]
        out.append(
            _Candidate(
                cluster=cluster,
                end=rep,
                spurs=[e for e in cluster.ends if e != rep],
                branch=float(dist[rep]),
                tip_thickness=float(tip.max()) if len(tip) else float(thick[0]),
                limb_thickness=float(np.median(along)) if len(along) else float(np.median(thick)),
            )
        )
        # A second pinned end in the same cluster (two fixed fingers of one hand) gets its own candidate.
        for extra in pinned[1:]:
            out.append(
                _Candidate(cluster, extra, [], float(dist[extra]), out[-1].tip_thickness, out[-1].limb_thickness)
            )
    if len(out) > _MAX_CANDIDATES:
        # The longest own branches are the limbs: a clothed body's folds, straps and props end in many
        # branches as far from the centre as a hand, each short of its own. Ranked by distance to the
        # centre, those pushed out a hand resting on the hip (its branch 0.07-0.13 of the diameter) or
        # a chubby head; ranked by own branch, on the broad benchmark (seed 1, 450 cases, finer grids
        # where unsure) the confident wrong labels went 69 -> 60 with the rig rate unchanged. With the
        # contact rule below, on seed 2 (450 other cases): all five right 328 -> 340, confident wrong
        # labels 57 -> 40.
        own = tree.own_branch_lengths()
        reach = [max(own[e] for e in c.cluster.ends) for c in out]
        keep = set(int(i) for i in np.argsort([-r for r in reach], kind="stable")[:_MAX_CANDIDATES])
        # The head is the shortest limb: keep the thickest-tipped candidate even when its branch is short.
        headlike = [i for i in range(len(out)) if out[i].branch > 0.1 * tree.diameter]
        keep |= set(sorted(headlike, key=lambda i: -out[i].tip_thickness)[:_HEADLIKE_CANDIDATES])
        keep |= {i for i, c in enumerate(out) if c.end in fixed_ends}
        out = [c for i, c in enumerate(out) if i in keep]
    return out


def _proportions(logic: LogicSkeleton | None, limb_joints: Mapping[str, str] | None = None) -> dict[str, float]:
    """Lengths of the spine, head, arm and leg chains, as shares of their sum."""
    tags = None
    if logic is not None:
        try:
            tags = find_limb_joints(logic, dict(limb_joints) if limb_joints else None)
        except InputError:  # limbs not named as expected: the proportions are only a prior
            tags = None
    if tags is None:
        values = dict(_DEFAULT_PROPORTIONS)
    else:
        world = logic.world_rest_transforms()[:, :3, 3]
        chains = {tag: tags.chain(logic, tag) for tag in LIMBS}
        shared = [j for j in chains["head"] if j in set(chains["left_hand"]) and j in set(chains["right_hand"])]
        chest = shared[-1]

        def length(chain: list[int]) -> float:
            return polyline_length(world[chain])

        def below(chain: list[int], joint: int) -> list[int]:
            return chain[chain.index(joint) :]

        values = {
            "spine": length(chains["head"][: chains["head"].index(chest) + 1]),
            "head": length(below(chains["head"], chest)),
            "arm": 0.5 * (length(below(chains["left_hand"], chest)) + length(below(chains["right_hand"], chest))),
            "leg": 0.5 * (length(chains["left_foot"]) + length(chains["right_foot"])),
        }
        if min(values["head"], values["arm"], values["leg"]) <= 0:
            values = dict(_DEFAULT_PROPORTIONS)
    total = sum(values.values())
    return {k: v / total for k, v in values.items()}


# --------------------------------------------------------------------------------------------------
# The assignment search
# --------------------------------------------------------------------------------------------------


class _Search:
    def __init__(
        self,
        tree: _Tree,
        candidates: list[_Candidate],
        proportions: dict[str, float],
        fixed: dict[str, int],
        surface: SurfaceDistance | None = None,
        between: np.ndarray | None = None,
    ):
        self.tree = tree
        self.cands = candidates
        self.proportions = proportions
        self.fixed = fixed
        self.rep = np.array([c.end for c in candidates], dtype=np.int64)
        self.dist = tree.distances_from(self.rep)  # (K, N)
        self.surface_graph = surface
        # (K, K) surface path lengths between the candidates' ends, or None. Each end stands for its
        # nearest skin vertex, the vertex that says which body part it is in.
        if between is None and surface is not None:
            between = surface.between(tree.g.positions[self.rep])
        self.surface_pairs = between

    # Enumerate (head, hand pair, foot pair) over candidate indices, honouring fixed tags.
    def _assignments(self) -> np.ndarray:
        k = len(self.cands)
        index_of = {c.end: i for i, c in enumerate(self.cands)}
        pin = {tag: index_of[node] for tag, node in self.fixed.items()}
        rows = []
        for h in range(k):
            if "head" in pin and pin["head"] != h:
                continue
            rest = [i for i in range(k) if i != h]
            for a1, a2 in itertools.combinations(rest, 2):
                if not _pair_ok(pin, "hand", a1, a2):
                    continue
                rest2 = [i for i in rest if i not in (a1, a2)]
                for f1, f2 in itertools.combinations(rest2, 2):
                    if _pair_ok(pin, "foot", f1, f2):
                        rows.append((h, a1, a2, f1, f2))
        return np.array(rows, dtype=np.int64).reshape(-1, 5)

    def _medians(self, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Tree median node of candidate triples (arrays of candidate indices)."""
        keys = np.sort(np.stack([a, b, c], axis=1), axis=1)
        unique, inverse = np.unique(keys, axis=0, return_inverse=True)
        total = self.dist[unique[:, 0]] + self.dist[unique[:, 1]] + self.dist[unique[:, 2]]
        return np.argmin(total, axis=1)[inverse.reshape(-1)]

    def energies(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Energy of every assignment row, its hip node and the chest's distance from the hip along the spine."""
        terms, hip, spine = self.energy_terms(rows)
        return np.sum(list(terms.values()), axis=0), hip, spine

    def energy_terms(self, rows: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
        """The energy's terms (name -> (R,)) of every assignment row, its hip node and spine length.

        The hip is the tree median of the feet and the head. Each hand joins the hip -> head path at
        ``t = (d(hip, hand) + d(hip, head) - d(hand, head)) / 2`` from the hip; the chest is the lower
        join (hands may leave the spine a few voxels apart), so the spine is ``min(t)`` long.
        """
        tree, dist = self.tree, self.dist
        h, a1, a2, f1, f2 = rows.T
        hip = self._medians(f1, f2, h)
        hubs = np.unique(hip)
        hub_row = np.searchsorted(hubs, hip)
        from_hip = tree.distances_from(hubs)[:, self.rep][hub_row]  # (R, K): hip -> each candidate end
        pick = lambda cand: from_hip[np.arange(len(rows)), cand]  # noqa: E731
        ends_dist = dist[:, self.rep]  # (K, K) between candidate ends
        scale = tree.diameter
        hip_head = pick(h)
        joins = [0.5 * (pick(a) + hip_head - ends_dist[a, h]) for a in (a1, a2)]
        # The chest is the higher join: an arm resting on the body may be rerouted through the
        # contact and join lower (down to the hip), but a spine needs one arm leaving above the hip.
        spine = np.maximum(joins[0], joins[1])

        lengths = {
            "head": hip_head - spine,
            "arm1": pick(a1) - joins[0],
            "arm2": pick(a2) - joins[1],
            "leg1": pick(f1),
            "leg2": pick(f2),
            "spine": spine,
        }
        terms = self._length_terms(lengths)
        # Both arms leave the spine at about one place (a tail or a leg taken for a hand leaves at the hip).
        terms["arm_joins"] = (np.abs(joins[0] - joins[1]) / (_JOIN_SPREAD * scale)) ** 2
        if self.surface_pairs is not None:
            # Along the surface a contact is no shortcut: where the five ends lie on one connected
            # surface, the chains are measured there (the two-hub fit: both arms leave one chest, so
            # the join spread says nothing more). On the broad benchmark's labelling at 0.65% (450
            # cases per seed, own skeleton) all five labels right went 285 -> 325 (seed 1) and
            # 312 -> 332 (seed 2), confident wrong labels 31 -> 16 and 23 -> 16; keeping the join
            # term cost 6 right labellings, and a term for the fit's residual changed nothing.
            chains, connected = _surface_chains(self.surface_pairs, rows)
            surface_terms = self._length_terms(chains)
            surface_terms["arm_joins"] = np.zeros(len(rows))
            for name, value in surface_terms.items():
                terms[name] = np.where(connected, value, terms[name])

        limb = np.array([c.limb_thickness for c in self.cands])
        tip = np.array([c.tip_thickness for c in self.cands])
        leg_t = 0.5 * (limb[f1] + limb[f2])
        arm_t = 0.5 * (limb[a1] + limb[a2])
        other_tip = np.maximum.reduce([tip[a1], tip[a2], tip[f1], tip[f2]])
        # On coarse voxels an end can have zero thickness: the ratio is then +inf, so the
        # penalty is too (such a leg or head is as implausible as it gets); numpy need not say so.
        with np.errstate(divide="ignore"):
            terms["leg_arm_thickness"] = (
                np.maximum(0.0, np.log(_LEG_ARM_THICKNESS * arm_t / leg_t)) / _THICKNESS_SIGMA
            ) ** 2
            terms["head_thickness"] = (
                np.maximum(0.0, np.log(_HEAD_TIP_THICKNESS * other_tip / tip[h])) / _THICKNESS_SIGMA
            ) ** 2

        # Candidates left out: the length of their own branch off the five chains.
        k = len(self.cands)
        chosen = np.zeros((len(rows), k), dtype=bool)
        chosen[np.arange(len(rows))[:, None], rows] = True
        terms["unexplained"] = np.zeros(len(rows))
        for x in range(k):
            off = np.minimum.reduce(
                [
                    0.5 * (ends_dist[x, f1] + ends_dist[x, f2] - ends_dist[f1, f2]),
                    0.5 * (ends_dist[x, a1] + ends_dist[x, a2] - ends_dist[a1, a2]),
                    0.5 * (ends_dist[x, h] + ends_dist[x, f1] - ends_dist[h, f1]),
                ]
            )
            excess = np.maximum(0.0, off / scale - _UNEXPLAINED_FREE) / _UNEXPLAINED_SIGMA
            terms["unexplained"] += np.where(chosen[:, x], 0.0, excess**2)
        return terms, hip, spine

    def _length_terms(self, lengths: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Chain-length and symmetry terms of (R,) chain lengths [mesh units] by chain name."""
        kinds = {"head": "head", "arm1": "arm", "arm2": "arm", "leg1": "leg", "leg2": "leg", "spine": "spine"}
        scale = self.tree.diameter
        eps = 0.03 * scale
        lengths = {k: np.maximum(v, 0.0) for k, v in lengths.items()}
        logs = {k: np.log((v + eps) / (self.proportions[kinds[k]] * scale + eps)) for k, v in lengths.items()}
        # One scale for the body: the mean log ratio of the five limbs (the spine is too unsure to set it).
        body = np.mean([logs[k] for k in ("head", "arm1", "arm2", "leg1", "leg2")], axis=0)
        terms = {}
        for k, v in logs.items():
            terms[f"length_{k}"] = ((v - body) / _LENGTH_SIGMA[kinds[k]]) ** 2
        terms["symmetry_arms"] = (np.log((lengths["arm1"] + eps) / (lengths["arm2"] + eps)) / _ARM_SYMMETRY_SIGMA) ** 2
        terms["symmetry_legs"] = (np.log((lengths["leg1"] + eps) / (lengths["leg2"] + eps)) / _SYMMETRY_SIGMA) ** 2
        return terms

    def proposal(self) -> LimbProposal:
        tree = self.tree
        rows = self._assignments()
        if not len(rows):
            raise SkeletonError(
                "no assignment of head, hands and feet fits the fixed limbs: check the --limbs values "
                f"(end nodes: {', '.join(map(str, tree.ends.tolist()))})"
            )
        energy, hips, spines = self.energies(rows)
        weight = np.exp(-0.5 * (energy - energy.min()))
        prob = weight / weight.sum()
        best = int(np.argmin(energy))
        h, a1, a2, f1, f2 = (int(v) for v in rows[best])
        hip = int(hips[best])
        spine_path = tree.path(hip, int(self.rep[h]))
        chest = int(spine_path[np.searchsorted(tree.arc(spine_path), spines[best] - 1e-9 * tree.diameter)])

        up = _unit(tree.g.positions[chest] - tree.g.positions[hip])
        if np.linalg.norm(up) == 0:
            up = _unit(tree.g.positions[self.rep[h]] - tree.g.positions[hip])
        sides = _Sides(self, up, hip, chest, h, (a1, a2), (f1, f2))
        labels, side_conf = sides.labels()
        head_group = self._head_group(h, (a1, a2, f1, f2), chest)
        if "head" not in self.fixed:
            labels["head"] = self._crown(head_group, hip, chest)

        fit_factor = float(np.exp(-max(0.0, float(energy[best]) - _FIT_ENERGY_FREE) / _FIT_ENERGY_SCALE))
        confidence, runner_up = self._marginals(rows, prob, labels, side_conf, fit_factor, h, hip, chest, head_group)
        terms, _, _ = self.energy_terms(rows[best : best + 1])
        doubt = {
            "hand": max(float(terms[k][0]) for k in ("length_arm1", "length_arm2", "symmetry_arms", "arm_joins")),
            "foot": max(float(terms[k][0]) for k in ("length_leg1", "length_leg2", "symmetry_legs")),
        }
        for tag in LIMBS:
            if tag not in self.fixed and tag != "head":
                contact = self._contact(labels, tag, hip, chest)
                if contact == "end" or (contact == "body" and doubt[tag.rpartition("_")[2]] > _CONTACT_DOUBT):
                    confidence[tag] *= _CONTACT_FACTOR
            confidence[tag] = float(np.clip(confidence[tag], 0.0, 1.0))
        return LimbProposal(
            labels=labels,
            confidence=confidence,
            runner_up=runner_up,
            front_cue=sides.cue,
            front=sides.front,
            up=up,
            hip_node=hip,
            chest_node=chest,
            cue_strengths=sides.strengths,
            fit_energy=float(energy[best]),
            end_nodes=tuple(int(e) for e in tree.ends),
            body_energy=self._body_energy(rows[best : best + 1]),
            energy_terms={k: float(v[0]) for k, v in terms.items()},
            alternative=_alternative(labels, confidence, runner_up, self.fixed),
        )

    def _marginals(
        self,
        rows: np.ndarray,
        prob: np.ndarray,
        labels: Mapping[str, int],
        side_conf: Mapping[str, float],
        fit_factor: float,
        h: int,
        hip: int,
        chest: int,
        head_group: list[int],
    ) -> tuple[dict[str, float], dict[str, int | None]]:
        """Each limb's confidence (before contact and clipping) and runner-up node from the (R,) row probabilities."""
        # Marginals: the head's candidate; each hand (foot) pair member, times the side's confidence.
        confidence, runner_up = {}, {}
        rep = self.rep
        k = len(rep)
        head_p = np.bincount(rows[:, 0], weights=prob, minlength=k)
        hand_p = np.bincount(rows[:, 1], weights=prob, minlength=k) + np.bincount(rows[:, 2], weights=prob, minlength=k)
        foot_p = np.bincount(rows[:, 3], weights=prob, minlength=k) + np.bincount(rows[:, 4], weights=prob, minlength=k)
        same_upper, same_lower = self._same_limb(chest), self._same_limb(hip)
        index_of = {int(e): i for i, e in enumerate(rep)}
        in_head = np.zeros(k, dtype=bool)
        in_head[head_group] = True
        for tag in LIMBS:
            part = tag.rpartition("_")[2]
            table = {"head": head_p, "hand": hand_p, "foot": foot_p}[part]
            i = h if part == "head" else index_of[labels[tag]]
            same = same_lower if part == "foot" else same_upper
            limb_p = float(table[same[i] | (in_head if part == "head" else False)].sum())
            if tag in self.fixed:
                confidence[tag] = 1.0
            elif part == "head":
                confidence[tag] = limb_p * fit_factor
            else:
                pinned_side = any(t in self.fixed for t in (f"left_{part}", f"right_{part}"))
                confidence[tag] = limb_p * fit_factor * (1.0 if pinned_side else side_conf[part])
            others = [int(rep[j]) for j in np.argsort(-table) if j != i and table[j] > 0]
            if part == "head":
                runner_up[tag] = others[0] if others else None
                continue
            mate = labels[("right_" if tag.startswith("left") else "left_") + part]
            spare = [n for n in others if n != mate]
            if tag in self.fixed:
                runner_up[tag] = None
            elif side_conf[part] < float(table[i]) or not spare:
                runner_up[tag] = mate  # the likelier mistake is a left/right swap
            else:
                runner_up[tag] = spare[0]
        return confidence, runner_up

    def _body_energy(self, best_row: np.ndarray) -> float:
        """The body-plan energy terms' sum for one (1, 5) assignment row, with human proportions."""
        # The body-plan energy uses human proportions whatever the skeleton (what is a human does not depend on it).
        human = _Search(self.tree, self.cands, _proportions(None), self.fixed, self.surface_graph, self.surface_pairs)
        human_terms, _, _ = human.energy_terms(best_row)
        return sum(float(v[0]) for k, v in human_terms.items() if k.startswith(_BODY_PLAN_TERMS))

    def _head_group(self, h: int, others: tuple[int, ...], chest: int) -> list[int]:
        """Candidates that are parts of the head ``h``: face stubs, ears, a crown split off at the neck.

        A candidate left out of the assignment belongs to the head where its branch leaves the five
        chains on the chest -> head path (or at the chest) and its end lies within one head length
        of the head's end.
        """
        a1, a2, f1, f2 = others
        rep = self.rep
        d = self.dist[:, rep]  # (K, K) between candidate ends
        to_chest = self.dist[:, chest]
        head_length = to_chest[h]
        positions = self.tree.g.positions
        group = [h]
        tolerance = 1e-6 * self.tree.diameter
        for x in range(len(rep)):
            if x in (h, *others):
                continue
            off_head = 0.5 * (d[x, h] + to_chest[x] - head_length)
            off_other = min(
                0.5 * (d[x, a1] + d[x, a2] - d[a1, a2]),
                0.5 * (d[x, f1] + d[x, f2] - d[f1, f2]),
                0.5 * (d[x, h] + d[x, f1] - d[h, f1]),
            )
            near = np.linalg.norm(positions[rep[x]] - positions[rep[h]]) <= head_length
            if off_head <= off_other + tolerance and near:
                group.append(x)
        return group

    def _crown(self, group: list[int], hip: int, chest: int) -> int:
        """The end of the head's candidates (spurs included) farthest from the hip: the crown, else the face.

        Along the surface no two points of a head are farther apart than half its circumference,
        about pi/2 head lengths (chest -> head end); an end farther than that from the head's end is
        a fingertip pressed on the face that the solid fused with it, and is passed over (broad
        benchmark at 0.65%, seed 1: 2 of 10 confident wrong labellings made right; seed 2 unchanged).
        """
        positions = self.tree.g.positions
        head = int(self.cands[group[0]].end)
        ends = [e for x in group for e in self.cands[x].cluster.ends]
        if head not in ends:  # a fixed second end of a cluster
            ends.append(head)
        if self.surface_graph is not None and len(ends) > 1:
            along = self.surface_graph.between(positions[[head, *ends]])[0, 1:]
            limit = 0.5 * np.pi * float(self.dist[group[0], chest])
            # On a separate part (eyes, a helmet) the surface cannot tell: such an end stays.
            ends = [e for e, d in zip(ends, along, strict=True) if e == head or not (np.isfinite(d) and d > limit)]
        reach = np.linalg.norm(positions[ends] - positions[hip], axis=1)
        return int(ends[int(np.argmax(reach))])

    def _contact(self, labels: Mapping[str, int], tag: str, hip: int, chest: int) -> str | None:
        """What the limb's end touches: ``"end"`` (another limb's end region), ``"body"`` (the trunk or
        the middle of a limb), or ``None``.

        At a contact the tree's cut of the loop may have rerouted the limb (the hand hanging from the
        hip, the elbow left as an end) or merged two limbs' ends, so its label is less sure.
        """
        tree = self.tree
        g = tree.g
        end = labels[tag]
        own = tree.path(end, chest if tag.endswith("hand") else hip)
        paths = [tree.path(labels[t], hip) for t in LIMBS if t != tag]  # each from its end
        in_end = [tree.arc(p) <= _CONTACT_END_SHARE * tree.diameter for p in paths]
        trunk = tree.path(hip, chest)
        nodes = np.concatenate([*paths, trunk])
        at_end = np.concatenate([*in_end, np.zeros(len(trunk), dtype=bool)])
        keep = ~np.isin(nodes, own)
        nodes, at_end = nodes[keep], at_end[keep]
        if not len(nodes):
            return None
        gap = np.linalg.norm(g.positions[nodes] - g.positions[end], axis=1) - g.thickness[nodes]
        close = gap < _CONTACT_SHARE * tree.diameter
        if not close.any():
            return None
        return "end" if at_end[close].any() else "body"

    def _same_limb(self, hub: int) -> np.ndarray:
        """(K, K) bool: candidates whose routes to ``hub`` share much of the shorter one (a candidate with itself)."""
        to_hub = self.dist[:, hub]
        between = self.dist[:, self.rep]
        shared = 0.5 * (to_hub[:, None] + to_hub[None, :] - between)
        same = shared > _SAME_LIMB_SHARE * np.minimum(to_hub[:, None], to_hub[None, :])
        np.fill_diagonal(same, True)
        return same


# The two-hub body: the feet hang from the hip, the head and hands from the chest, hip -> chest the
# spine. Each of the 10 distances between the five ends (head, hand 1, hand 2, foot 1, foot 2) is a sum
# of chains (head, arm1, arm2, leg1, leg2, spine): e.g. foot 1 -> hand 2 = leg1 + spine + arm2.
_END_PAIRS = ((3, 4), (1, 2), (0, 1), (0, 2), (3, 0), (4, 0), (3, 1), (3, 2), (4, 1), (4, 2))
_CHAINS_OF_PAIR = np.array(
    [
        [0, 0, 0, 1, 1, 0],
        [0, 1, 1, 0, 0, 0],
        [1, 1, 0, 0, 0, 0],
        [1, 0, 1, 0, 0, 0],
        [1, 0, 0, 1, 0, 1],
        [1, 0, 0, 0, 1, 1],
        [0, 1, 0, 1, 0, 1],
        [0, 0, 1, 1, 0, 1],
        [0, 1, 0, 0, 1, 1],
        [0, 0, 1, 0, 1, 1],
    ],
    dtype=np.float64,
)
_CHAIN_FIT = np.linalg.pinv(_CHAINS_OF_PAIR)  # (6, 10) least squares: chain lengths from the distances


def _surface_chains(surface: np.ndarray, rows: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Chain lengths [mesh units] of each (head, hand, hand, foot, foot) row fitted to the surface
    distances between its ends (least squares of the two-hub body), and whether all five lie on one
    connected surface (R,) bool."""
    pairs = np.stack([surface[rows[:, i], rows[:, j]] for i, j in _END_PAIRS], axis=1)  # (R, 10)
    connected = np.isfinite(pairs).all(axis=1)
    chains = np.where(connected[:, None], pairs, 0.0) @ _CHAIN_FIT.T  # (R, 6)
    names = ("head", "arm1", "arm2", "leg1", "leg2", "spine")
    return {name: chains[:, i] for i, name in enumerate(names)}, connected


def _pair_ok(pin: dict[str, int], part: str, x: int, y: int) -> bool:
    for side in ("left", "right"):
        tag = f"{side}_{part}"
        if tag in pin and pin[tag] not in (x, y):
            return False
    return True


# --------------------------------------------------------------------------------------------------
# Left and right
# --------------------------------------------------------------------------------------------------


class _Sides:
    """Front direction from the feet, face and knees; left/right of the hand and foot pairs."""

    def __init__(self, search: _Search, up, hip, chest, head, hands, feet):
        self.s = search
        self.tree = search.tree
        self.up = up
        self.hip, self.chest, self.head = hip, chest, head
        self.hands, self.feet = hands, feet
        scale = self.tree.diameter
        self.leg_paths = [self.tree.path(hip, int(search.rep[f])) for f in feet]
        self.arm_paths = [self.tree.path(chest, int(search.rep[a])) for a in hands]
        # Where each limb leaves the trunk: a short way along its path from the hub.
        self.arm_roots = [self._root_point(p, 0.08 * scale) for p in self.arm_paths]
        self.leg_roots = [self._root_point(p, 0.06 * scale) for p in self.leg_paths]
        lateral = [
            _flat(self.arm_roots[0] - self.arm_roots[1], up),
            _flat(self.leg_roots[0] - self.leg_roots[1], up),
        ]
        self.lateral = lateral
        cues = {"feet": self._feet_cue(), "face": self._face_cue(), "knees": self._knee_cue()}
        self.cue_vectors = cues
        # Each cue votes on the sign of front along the axis front0 = lateral x up of each pair.
        axis = self._front_axis()
        strengths = {name: float(np.dot(v, axis)) for name, v in cues.items()}
        total = sum(_CUE_WEIGHTS[n] * strengths[n] for n in cues)
        sign = 1.0 if total >= 0 else -1.0
        self.front = _unit(sign * axis) if np.linalg.norm(axis) > 0 else np.zeros(3)
        self.strengths = {n: sign * strengths[n] for n in cues}
        contributions = {n: _CUE_WEIGHTS[n] * self.strengths[n] for n in cues}
        decisive = max(contributions, key=contributions.get)
        self.cue = decisive if contributions[decisive] > 0.02 else "none"
        self.agreed = abs(total)

    def _root_point(self, nodes, distance):
        return self.tree.point_at(nodes, min(distance, 0.3 * self.tree.arc(nodes)[-1]))

    def _front_axis(self) -> np.ndarray:
        """A front direction up to its sign: lateral x up, from the arm and leg pairs (sign-aligned)."""
        arms, legs = self.lateral
        if np.dot(arms, legs) < 0:
            legs = -legs
        weights = np.array([np.linalg.norm(arms), np.linalg.norm(legs)])
        lateral = _unit(_unit(arms) * weights[0] + _unit(legs) * weights[1])
        return _unit(np.cross(lateral, self.up))

    def _feet_cue(self) -> np.ndarray:
        vectors = []
        for nodes in self.leg_paths:
            s = self.tree.arc(nodes)
            total = s[-1]
            if total <= 0:
                continue
            ankle = self.tree.point_at(nodes, 0.8 * total)
            knee = self.tree.point_at(nodes, 0.55 * total)
            shin = _unit(ankle - knee)
            toe = self.tree.g.positions[nodes[-1]] - ankle
            forward = toe - np.dot(toe, shin) * shin
            vectors.append(_flat(forward, self.up) / total)
        return np.mean(vectors, axis=0) * 4.0 if vectors else np.zeros(3)

    def _face_cue(self) -> np.ndarray:
        cand = self.s.cands[self.head]
        if not cand.spurs:
            return np.zeros(3)
        g = self.tree.g
        crown = g.positions[cand.end]
        axis = _unit(crown - g.positions[self.chest])
        base = self.tree.point_at(self.tree.path(cand.end, self.chest), 0.05 * self.tree.diameter)
        total = np.zeros(3)
        for spur in cand.spurs:
            offset = g.positions[spur] - base
            total += offset - np.dot(offset, axis) * axis
        head_length = max(self.tree.distances_from(np.array([cand.end]))[0][self.chest], 1e-12)
        return _flat(total, self.up) / head_length

    def _knee_cue(self) -> np.ndarray:
        vectors = []
        for nodes in self.leg_paths:
            s = self.tree.arc(nodes)
            total = s[-1]
            if total <= 0:
                continue
            hip = self.tree.point_at(nodes, 0.1 * total)
            ankle = self.tree.point_at(nodes, 0.8 * total)
            line = _unit(ankle - hip)
            best = np.zeros(3)
            for frac in np.linspace(0.3, 0.65, 8):
                p = self.tree.point_at(nodes, frac * total)
                off = (p - hip) - np.dot(p - hip, line) * line
                if np.linalg.norm(off) > np.linalg.norm(best):
                    best = off
            vectors.append(_flat(best, self.up) / total)
        return np.mean(vectors, axis=0) * 3.0 if vectors else np.zeros(3)

    def labels(self) -> tuple[dict[str, int], dict[str, float]]:
        rep = self.s.rep
        labels = {"head": int(rep[self.head])}
        side_conf = {}
        left_dir = np.cross(self.up, self.front)
        for part, pair, roots in (("hand", self.hands, self.arm_roots), ("foot", self.feet, self.leg_roots)):
            x = [float(np.dot(r, left_dir)) for r in roots]
            left, right = (pair[0], pair[1]) if x[0] >= x[1] else (pair[1], pair[0])
            pinned = {t: self.s.fixed[t] for t in (f"left_{part}", f"right_{part}") if t in self.s.fixed}
            if pinned:
                nodes = {int(rep[pair[0]]), int(rep[pair[1]])}
                if f"left_{part}" in pinned:
                    labels[f"left_{part}"] = pinned[f"left_{part}"]
                    labels[f"right_{part}"] = (nodes - {pinned[f"left_{part}"]}).pop()
                else:
                    labels[f"right_{part}"] = pinned[f"right_{part}"]
                    labels[f"left_{part}"] = (nodes - {pinned[f"right_{part}"]}).pop()
                side_conf[part] = 1.0
                continue
            labels[f"left_{part}"], labels[f"right_{part}"] = int(rep[left]), int(rep[right])
            separation = abs(x[0] - x[1]) / max(np.linalg.norm(roots[0] - roots[1]), 1e-12)
            side_conf[part] = 0.5 + 0.5 * (1.0 - np.exp(-self.agreed * separation / _SIDE_STRENGTH_SCALE))
        return {tag: labels[tag] for tag in LIMBS}, side_conf


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else np.zeros(3)


def _flat(v: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``v`` without its component along the unit vector ``up``."""
    return v - np.dot(v, up) * up


# --------------------------------------------------------------------------------------------------
# Messages and fixed labels
# --------------------------------------------------------------------------------------------------


def _alternative(
    labels: Mapping[str, int], confidence: Mapping[str, float], runner_up: Mapping[str, int | None], fixed
) -> dict[str, int] | None:
    """The labelling with the least confident free label's runner-up swapped in (a swap, or another end)."""
    free = [tag for tag in LIMBS if tag not in fixed and runner_up.get(tag) is not None]
    if not free:
        return None
    tag = min(free, key=lambda t: confidence[t])
    other = dict(labels)
    holder = next((t for t in LIMBS if labels[t] == runner_up[tag]), None)
    if holder is not None:
        other[holder] = labels[tag]
    other[tag] = int(runner_up[tag])
    return other


def _labelling(labels: Mapping[str, int]) -> str:
    return " ".join(f"{tag}={labels[tag]}" for tag in LIMBS)


def not_human_message(proposal: LimbProposal) -> str:
    """Why the ends do not form a human body: the body-plan terms that weigh most, in words."""
    words = {
        "length_head": "the head chain's length",
        "length_spine": "the spine's length",
        "length_arm1": "an arm's length",
        "length_arm2": "an arm's length",
        "length_leg1": "a leg's length",
        "length_leg2": "a leg's length",
        "unexplained": "long branches that are no limb (a tail, a second body)",
        "head_thickness": "a head thinner than the hands and feet",
    }
    terms = {k: v for k, v in proposal.energy_terms.items() if k in words and v >= 1.0}
    found = ", ".join(dict.fromkeys(words[k] for k in sorted(terms, key=lambda k: -terms[k]))) or "its proportions"
    return (
        f"the mesh does not look like a human (biped): its {len(proposal.end_nodes)} end nodes form no head, "
        f"two arms and two legs of human proportions (best guess {_labelling(proposal.labels)}, body-plan "
        f"energy {proposal.body_energy:.1f} where human bodies stay below {NOT_HUMAN_ENERGY:g}; off: {found}). "
        "rigwarp rigs human-like meshes; to rig this one anyway, give all five limbs with --limbs"
    )


def low_confidence_message(geometric: GeometricSkeleton, proposal: LimbProposal, threshold: float) -> str:
    shown = ", ".join(
        f"{tag}={proposal.labels[tag]} ({proposal.confidence[tag]:.2f}"
        + (f", else {proposal.runner_up[tag]}" if proposal.runner_up.get(tag) is not None else "")
        + ")"
        for tag in LIMBS
    )
    unsure = [tag for tag in LIMBS if proposal.confidence[tag] < threshold]
    close = (
        f"; the two likeliest labellings are {_labelling(proposal.labels)} and {_labelling(proposal.alternative)}"
        if proposal.alternative is not None
        else ""
    )
    return (
        f"automatic limb labels are not confident enough (below {threshold:.2f} for {', '.join(unsure)}; "
        f"left/right cue: {proposal.front_cue}): proposed {shown}{close}. End nodes: {end_listing(geometric, 30)}. "
        f"Check them with `rigwarp inspect MESH` and complete: {format_limbs_line(proposal.labels)} "
        "(fix only the wrong ones, e.g. --limbs head=ID, and the rest is inferred)"
    )
