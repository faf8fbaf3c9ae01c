"""Anchoring N robots: components of accepted matches, chained poses, joint refinement."""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from merging.config import MergeConfig
from merging.features import MapFeatures
from merging.pairwise import PairMatch
from merging.robust_least_squares import soft_l1_least_squares
from merging.verify import verify
from schemas.geometry import Pose, compose, invert, transform_points

__all__ = [
    "Anchoring",
    "AnchoringMemo",
    "GroupAnchoring",
    "anchor_robots",
    "anchoring_key",
    "edge_residuals",
]


@dataclass(frozen=True)
class GroupAnchoring:
    """The anchoring of one group of robots joined by accepted matches (kept between merges).

    A group is a connected component of the accepted matches before any is dropped; the
    contradicted matches it drops may split it into several components.

    Attributes
    ----------
    components : list of list of str
        Its components, each sorted.
    roots : list of str
        Each component's root.
    poses : dict of str to (x, y, theta)
        Pose of each member's frame in its component's frame.
    parent : dict of str to str or None
    edges : dict of (str, str) to PairMatch
        The kept matches and confirmations among its members.
    dropped : list of (str, str)
    """

    components: list[list[str]]
    roots: list[str]
    poses: dict[str, Pose]
    parent: dict[str, str | None]
    edges: dict[tuple[str, str], PairMatch]
    dropped: list[tuple[str, str]]


AnchoringMemo = Mapping[Hashable, GroupAnchoring]
"""Groups' anchorings by everything they depend on (:func:`anchor_robots`'s ``memo``;
:attr:`Anchoring.groups` of the last merge)."""


@dataclass
class Anchoring:
    """Where each robot's frame sits.

    Attributes
    ----------
    components : list of list of str
        Robot ids per component; component 0 is the main one (frame ``merged``).
    roots : list of str
        The robot whose frame is each component's frame.
    poses : dict of str to (x, y, theta)
        Pose of each robot's frame in its component's frame.
    parent : dict of str to str or None
        The robot each one was joined through (None for roots).
    edges : dict of (str, str) to PairMatch
        The accepted matches kept after the consistency check, keyed (a, b) with the
        match giving B's pose in A's frame.
    dropped : list of (str, str)
        Accepted matches dropped because the joint poses contradicted them.
    groups : dict of hashable to GroupAnchoring
        Each group's result by its key, when :func:`anchor_robots` was given a memo: the
        memo to pass to the next merge.
    """

    components: list[list[str]]
    roots: list[str]
    poses: dict[str, Pose]
    parent: dict[str, str | None]
    edges: dict[tuple[str, str], PairMatch] = field(default_factory=dict)
    dropped: list[tuple[str, str]] = field(default_factory=list)
    groups: dict[Hashable, GroupAnchoring] = field(default_factory=dict)

    def component_of(self, robot_id: str) -> int:
        """Index of the component holding ``robot_id``."""
        for index, members in enumerate(self.components):
            if robot_id in members:
                return index
        raise KeyError(robot_id)


def _relative(match: PairMatch, frm: str) -> Pose:
    """Pose of the other robot's frame in ``frm``'s frame, from one accepted match."""
    assert match.pose is not None
    return match.pose if frm == match.robot_a else invert(match.pose)


def _chain(
    members: list[str], root: str, edges: Mapping[tuple[str, str], PairMatch]
) -> tuple[dict[str, Pose], dict[str, str | None]]:
    """Poses by chaining matches along a maximum-evidence spanning tree from the root."""
    g = nx.Graph()
    g.add_nodes_from(members)
    for (a, b), match in edges.items():
        if a in g and b in g:
            assert match.best is not None
            g.add_edge(a, b, weight=match.best.evidence, key=(a, b))
    tree = nx.maximum_spanning_tree(g, weight="weight")
    poses: dict[str, Pose] = {root: (0.0, 0.0, 0.0)}
    parent: dict[str, str | None] = {root: None}
    for u, v in nx.bfs_edges(tree, root):
        key = g.edges[u, v]["key"]
        poses[v] = compose(poses[u], _relative(edges[key], u))
        parent[v] = u
    return poses, parent


def _pose_anchors() -> NDArray[np.float64]:
    """Four points 2 m around a frame's origin, standing in for a match with no landmarks.

    A grid-only match (:func:`merging.combine.grid_alignment`) has a pose but no landmark
    correspondences; the joint refinement and the residual check use these points of B
    and their images under the match's pose instead.
    """
    return np.array([[2.0, 0.0], [0.0, 2.0], [-2.0, 0.0], [0.0, -2.0]])


def edge_residuals(
    poses: Mapping[str, Pose],
    edges: Mapping[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
) -> dict[tuple[str, str], float]:
    """Median distance between each match's anchors under the given poses, metres."""
    out: dict[tuple[str, str], float] = {}
    for (a, b), match in edges.items():
        if a not in poses or b not in poses or match.best is None:
            continue
        if match.best.count == 0:  # a grid-only match: its own pose is its anchors
            pb = _pose_anchors()
            pa = transform_points(compose(invert(poses[a]), poses[b]), pb)
            moved = transform_points(match.best.pose, pb)
            out[(a, b)] = float(np.median(np.linalg.norm(pa - moved, axis=1)))
            continue
        pa = transform_points(poses[a], features[a].xy[match.best.a])
        pb = transform_points(poses[b], features[b].xy[match.best.b])
        out[(a, b)] = float(np.median(np.linalg.norm(pa - pb, axis=1)))
    return out


def _anchor_points(
    used: Sequence[tuple[tuple[str, str], PairMatch]],
    features: Mapping[str, MapFeatures],
    slot: Mapping[str, int],
) -> tuple[
    NDArray[np.float64],
    NDArray[np.float64],
    NDArray[np.int64],
    NDArray[np.int64],
    NDArray[np.float64],
]:
    """Every match's anchors stacked for the joint refinement.

    Returns
    -------
    pa, pb : ndarray of shape (m, 2)
        Anchor positions in A's and in B's frame, metres (a grid-only match contributes
        :func:`_pose_anchors` and their images under its pose).
    sa, sb : ndarray of shape (m,), int64
        Slot of A's and of B's pose in the stacked pose array.
    sqrt_w : ndarray of shape (m,)
        Square roots of the anchors' kind weights.
    """
    pa_parts: list[NDArray[np.float64]] = []
    pb_parts: list[NDArray[np.float64]] = []
    sa_parts: list[NDArray[np.int64]] = []
    sb_parts: list[NDArray[np.int64]] = []
    w_parts: list[NDArray[np.float64]] = []
    for (a, b), m in used:
        assert m.best is not None
        if m.best.count == 0:  # a grid-only match pulls through points placed by its pose
            pb = _pose_anchors()
            pa = transform_points(m.best.pose, pb)
            w = np.ones(pb.shape[0])
        else:
            pa, pb, w = features[a].xy[m.best.a], features[b].xy[m.best.b], m.best.weights
        pa_parts.append(pa)
        pb_parts.append(pb)
        sa_parts.append(np.full(pa.shape[0], slot[a], dtype=np.int64))
        sb_parts.append(np.full(pa.shape[0], slot[b], dtype=np.int64))
        w_parts.append(np.asarray(w, dtype=np.float64))
    return (
        np.concatenate(pa_parts),
        np.concatenate(pb_parts),
        np.concatenate(sa_parts),
        np.concatenate(sb_parts),
        np.sqrt(np.concatenate(w_parts)),
    )


def _refine(
    members: list[str],
    root: str,
    poses: dict[str, Pose],
    edges: Mapping[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
) -> dict[str, Pose]:
    """Joint least squares over every accepted match's anchors, the root held fixed.

    Minimises ``sum over matches (a, b), anchors (i, j) of
    w_ij |T_a p_i - T_b p_j|^2`` (soft-L1 robust loss) over the non-root poses, a small
    pose-graph problem solved by Levenberg-Marquardt on its sparse normal equations
    (:func:`merging.robust_least_squares.soft_l1_least_squares`), so that a robot
    matched to several others sits where all of them agree and chained transforms stay
    consistent. The residuals and their analytic Jacobian are evaluated for all anchors
    at once (each residual depends on two poses only).

    The solver starts from the chained poses and stops when a step lowers the cost by
    less than 1e-14 of it, so the optimum does not depend on the start beyond about a
    micrometre. Starting a later pruning round from the previous round's solution
    instead was measured (with SciPy's solver) and saved nothing: 9, 8, 6 and 5 function
    evaluations for the four solves of a 29-robot group against 9, 6, 5 and 5 from the
    chained poses (bench fleet's 40-robot space).
    """
    free = [r for r in members if r != root]
    used = [(k, m) for k, m in edges.items() if k[0] in poses and k[1] in poses]
    if not free or len(used) <= len(free):  # a tree: chaining is already optimal
        return poses
    slot = {r: i for i, r in enumerate(free)}
    slot[root] = len(free)  # a fixed row of zeros after the free poses
    x0 = np.array([v for r in free for v in poses[r]], dtype=np.float64)
    pa, pb, sa, sb, sqrt_w = _anchor_points(used, features, slot)
    m = pa.shape[0]
    n_free = len(free)

    def stacked(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.vstack([x.reshape(n_free, 3), np.zeros((1, 3))])

    def rotated(
        p: NDArray[np.float64], theta: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        c, s = np.cos(theta), np.sin(theta)
        return c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], c, s

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        q = stacked(x)
        ax, ay, _, _ = rotated(pa, q[sa, 2])
        bx, by, _, _ = rotated(pb, q[sb, 2])
        d = np.empty((m, 2))
        d[:, 0] = (ax + q[sa, 0] - bx - q[sb, 0]) * sqrt_w
        d[:, 1] = (ay + q[sa, 1] - by - q[sb, 1]) * sqrt_w
        return d.ravel()  # x0, y0, x1, y1, ...

    rows_x = 2 * np.arange(m)
    rows = np.concatenate([rows_x, rows_x + 1, rows_x, rows_x + 1] * 2)

    cols = np.concatenate(
        [3 * sa, 3 * sa + 1, 3 * sa + 2, 3 * sa + 2, 3 * sb, 3 * sb + 1, 3 * sb + 2, 3 * sb + 2]
    )
    keep = cols < 3 * n_free  # the root's columns are not variables
    rows, cols = rows[keep], cols[keep]

    def jacobian(x: NDArray[np.float64]) -> sp.csr_matrix:
        # d(R(t) p + tr)/dt = (-(s px + c py), c px - s py): the rotated point turned by 90 deg
        q = stacked(x)
        ax, ay, _, _ = rotated(pa, q[sa, 2])
        bx, by, _, _ = rotated(pb, q[sb, 2])
        w = sqrt_w
        values = np.concatenate([w, w, -ay * w, ax * w, -w, -w, by * w, -bx * w])
        # one entry per (row, column): no duplicates to sum
        return sp.csr_matrix((values[keep], (rows, cols)), shape=(2 * m, 3 * n_free))

    # Levenberg-Marquardt on the normal equations of the sparse Jacobian: about 5-30
    # iterations of a few milliseconds. SciPy's exact trust-region steps (an SVD of the
    # dense Jacobian each iteration) took 0.6 s per solve of a 50-robot group; its lsmr
    # steps stopped short of the optimum by centimetres at the default tolerances and
    # needed over a thousand iterations at 1e-10 (30 robots of bench fleet's big space).
    solution, _ = soft_l1_least_squares(residuals, jacobian, x0, f_scale=0.5)
    out = {root: (0.0, 0.0, 0.0)}
    for r in free:
        k = 3 * slot[r]
        x, y, t = (float(v) for v in solution[k : k + 3])
        out[r] = (x, y, math.remainder(t, 2 * math.pi))
    return out


def _overlapping_pairs(
    members: list[str],
    poses: Mapping[str, Pose],
    features: Mapping[str, MapFeatures],
    config: MergeConfig,
) -> list[tuple[str, str]]:
    """The pairs of ``members`` (in ``itertools.combinations`` order) that can share an anchor.

    Verification pairs landmarks no farther apart than ``max_match_radius``
    (:func:`merging.verify.verify`); two robots whose landmarks' bounding boxes, placed
    by their poses, are farther apart than that along x or y have no inlier at their
    chained pose, so verifying them could not confirm anything. The test is exact and
    vectorised over all pairs, so a component of 100 robots spread over a building
    verifies the few thousand pairs that overlap rather than all 4950.
    """
    if config.decision.min_anchors < 1:  # an alignment without inliers could pass
        return list(itertools.combinations(members, 2))
    n = len(members)
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    for i, r in enumerate(members):
        if features[r].size:
            placed = transform_points(poses[r], features[r].xy)
            lo[i], hi[i] = placed.min(axis=0), placed.max(axis=0)
    gap = np.maximum(lo[:, None, :] - hi[None, :, :], lo[None, :, :] - hi[:, None, :]).max(axis=2)
    # 1 mm of slack for the rounding of the two poses composed
    near = gap <= config.verification.max_match_radius + 1e-3
    first, second = np.nonzero(np.triu(near, k=1))
    return [(members[i], members[j]) for i, j in zip(first.tolist(), second.tolist(), strict=True)]


def _confirm_chained(
    components: list[list[str]],
    poses: Mapping[str, Pose],
    edges: dict[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
    config: MergeConfig,
) -> int:
    """Check pairs joined only through others against their chained pose; keep the agreeing.

    Two robots placed in one component through a third may overlap each other too. Their
    chained relative pose is a single hypothesis, not the best of many, so it needs no
    allowance for the look-elsewhere effect: it is verified directly and kept as an edge
    when it has ``min_anchors`` anchors and ``min_evidence_chained`` nats. These edges
    let the joint refinement pull every overlapping pair together, not only tree edges.
    Returns how many edges were added.
    """
    added = 0
    for members in components:
        for a, b in _overlapping_pairs(sorted(members), poses, features, config):
            if (a, b) in edges or (b, a) in edges:
                continue
            guess = compose(invert(poses[a]), poses[b])
            alignment = verify(features[a], features[b], guess, None, config)
            if (
                alignment.anchor_count(config.decision.anchor_kind_weight)
                >= config.decision.min_anchors
                and alignment.evidence >= config.anchoring.min_evidence_chained
            ):
                edges[(a, b)] = PairMatch(
                    a,
                    b,
                    None,
                    "confirmed through the chained poses",
                    alignment,
                    confidence=0.0,
                )
                added += 1
    return added


def anchoring_key(features: MapFeatures) -> str:
    """Digest of what the anchoring reads of one map: landmark positions, kinds, exits, links.

    Detection and visit counters, the trajectory and the grid do not move a robot's
    frame; a map whose key is unchanged places its robot where it did.

    Parameters
    ----------
    features : MapFeatures

    Returns
    -------
    str
        32 hex digits (BLAKE2b).
    """
    digest = hashlib.blake2b(digest_size=16)
    digest.update(b"compass" if features.compass else b"odometry")
    for array in (features.xy, features.kinds, features.exits, features.links):
        digest.update(str(array.shape).encode())
        digest.update(np.ascontiguousarray(array).tobytes())
    return digest.hexdigest()


def _match_key(match: PairMatch) -> Hashable:
    """What the anchoring reads of an accepted match (its pose, evidence and anchors)."""
    best = match.best
    assert best is not None
    return (
        match.robot_a,
        match.robot_b,
        best.pose,
        best.evidence,
        best.a.tobytes(),
        best.b.tobytes(),
        best.weights.tobytes(),
    )


def _anchor_group(
    members: list[str],
    edges: dict[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
    previous_roots: Sequence[str],
    config: MergeConfig,
) -> GroupAnchoring:
    """Chaining, joint refinement, pruning and confirmation within one group."""
    confirmations: set[tuple[str, str]] = set()  # edges that only confirm chained poses
    dropped: list[tuple[str, str]] = []
    confirmed = False
    components: list[list[str]] = []
    roots: list[str] = []
    poses: dict[str, Pose] = {}
    parent: dict[str, str | None] = {}
    for _ in range(config.anchoring.max_pruning_rounds + 1):
        # Components and the spanning tree come from accepted matches only; confirmations
        # join the joint refinement and the fusion, never the tree.
        accepted = {k: m for k, m in edges.items() if k not in confirmations}
        graph = nx.Graph()
        graph.add_nodes_from(members)
        graph.add_edges_from(accepted)
        components = sorted(sorted(c) for c in nx.connected_components(graph))
        where = {r: i for i, part in enumerate(components) for r in part}
        for key in [k for k in confirmations if where[k[0]] != where[k[1]]]:
            confirmations.discard(key)
            del edges[key]
        roots, poses, parent = [], {}, {}
        for part in components:
            root = next((r for r in previous_roots if r in part), part[0])
            roots.append(root)
            chained, up = _chain(part, root, accepted)
            poses.update(_refine(part, root, chained, edges, features))
            parent.update(up)
        bad = {
            k: r
            for k, r in edge_residuals(poses, edges, features).items()
            if r > config.anchoring.max_edge_residual
        }
        if not bad:
            if confirmed:
                break
            confirmed = True
            before = set(edges)
            if not _confirm_chained(components, poses, edges, features, config):
                break
            confirmations |= set(edges) - before
            continue
        worst = max(bad, key=lambda k: bad[k])
        dropped.append(worst)
        confirmations.discard(worst)
        del edges[worst]
    return GroupAnchoring(components, roots, poses, parent, edges, dropped)


def anchor_robots(
    robot_ids: Sequence[str],
    matches: Mapping[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
    previous_roots: Sequence[str] = (),
    config: MergeConfig | None = None,
    *,
    memo: AnchoringMemo | None = None,
) -> Anchoring:
    """Group robots into components of accepted matches and place each robot's frame.

    Every robot joins its component through its best-supported match (a maximum-evidence
    spanning tree from the root); when a component has more accepted matches than a tree
    needs, all poses are refined jointly, and a match the joint solution contradicts by
    more than 1.5 m (median anchor distance) is dropped and the component recomputed.
    Pairs joined only through others are then verified at their chained pose and, where
    they agree, added before a last joint refinement (:func:`_confirm_chained`).

    Each group of robots joined by accepted matches is solved on its own (dropping a
    match and solving again at most ``max_pruning_rounds`` times per group), so with a
    ``memo`` a group whose members, maps, accepted matches and previous roots are all
    unchanged (:func:`anchoring_key`) since the merge that filled the memo is not
    solved again: its result is
    the one solving would give, and a merge after one robot posted solves only that
    robot's group.

    Parameters
    ----------
    robot_ids : sequence of str
    matches : mapping of (a, b) to PairMatch
        Pairwise results; only accepted ones are used.
    features : mapping of str to MapFeatures
    previous_roots : sequence of str
        Roots of the last merge, component 0's first: kept as roots when still present,
        so the merged frame does not jump between versions.
    config : MergeConfig, optional
    memo : AnchoringMemo, optional
        Groups' results from the last merge (its :attr:`Anchoring.groups`; keep them per
        space, next to the MatchCache).

    Returns
    -------
    Anchoring
    """
    config = config or MergeConfig()
    map_keys = {r: anchoring_key(features[r]) for r in robot_ids} if memo is not None else {}
    edges = {k: m for k, m in matches.items() if m.accepted and m.best is not None}
    graph = nx.Graph()
    graph.add_nodes_from(sorted(robot_ids))
    graph.add_edges_from(edges)
    components: list[list[str]] = []
    roots: list[str] = []
    kept: dict[tuple[str, str], PairMatch] = {}
    poses: dict[str, Pose] = {}
    parent: dict[str, str | None] = {}
    dropped: list[tuple[str, str]] = []
    groups: dict[Hashable, GroupAnchoring] = {}
    for group in sorted(sorted(c) for c in nx.connected_components(graph)):
        inside = set(group)
        mine = {k: m for k, m in edges.items() if k[0] in inside}
        key: Hashable = None
        part: GroupAnchoring | None = None
        if memo is not None:
            # without previous roots each part's root is its first member, as when the
            # group's first member was the previous root: one key for both
            kept_roots = tuple(r for r in previous_roots if r in inside) or (group[0],)
            key = (
                config,
                tuple((r, map_keys[r]) for r in group),
                kept_roots,
                tuple(sorted((k, _match_key(m)) for k, m in mine.items())),
            )
            part = memo.get(key)
        if part is None:
            part = _anchor_group(group, dict(mine), features, previous_roots, config)
        if memo is not None:
            groups[key] = part
        components.extend(list(c) for c in part.components)
        roots.extend(part.roots)
        # this merge's match objects (their reasons and confidences are the news);
        # confirmations are the group's own
        kept.update({k: mine.get(k, m) for k, m in part.edges.items()})
        poses.update(part.poses)
        parent.update(part.parent)
        dropped.extend(part.dropped)
    # Biggest first; the previous main root's component wins ties.
    previous_main = previous_roots[0] if previous_roots else None
    order = sorted(
        range(len(components)),
        key=lambda i: (-len(components[i]), previous_main not in components[i], components[i][0]),
    )
    return Anchoring(
        [components[i] for i in order],
        [roots[i] for i in order],
        poses,
        parent,
        kept,
        dropped,
        groups,
    )
