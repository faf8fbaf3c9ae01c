"""Anchoring N robots: components of accepted matches, chained poses, joint refinement."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from merging.config import MergeConfig
from merging.features import MapFeatures
from merging.pairwise import PairMatch
from merging.verify import verify
from schemas.geometry import Pose, compose, invert, transform_points

__all__ = ["Anchoring", "anchor_robots", "edge_residuals"]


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
    """

    components: list[list[str]]
    roots: list[str]
    poses: dict[str, Pose]
    parent: dict[str, str | None]
    edges: dict[tuple[str, str], PairMatch] = field(default_factory=dict)
    dropped: list[tuple[str, str]] = field(default_factory=list)

    def component_of(self, robot_id: str) -> int:
        """Index of the component holding ``robot_id``."""
        for index, members in enumerate(self.components):
            if robot_id in members:
                return index
        raise KeyError(robot_id)


def _ordered_components(graph: nx.Graph, previous_root: str | None) -> list[list[str]]:
    """Components, biggest first; the previous main root's component wins ties."""
    comps = [sorted(c) for c in nx.connected_components(graph)]
    comps.sort(key=lambda c: (-len(c), previous_root not in c, c[0]))
    return comps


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


def _refine(
    members: list[str],
    root: str,
    poses: dict[str, Pose],
    edges: Mapping[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
) -> dict[str, Pose]:
    """Joint least squares over every accepted match's anchors, the root held fixed.

    Minimises ``sum over matches (a, b), anchors (i, j) of
    |T_a p_i - T_b p_j|^2`` over the non-root poses (a small pose-graph problem solved
    with scipy's trust-region least squares), so that a robot matched to several others
    sits where all of them agree and chained transforms stay consistent.
    """
    free = [r for r in members if r != root]
    used = [(k, m) for k, m in edges.items() if k[0] in poses and k[1] in poses]
    if not free or len(used) <= len(free):  # a tree: chaining is already optimal
        return poses
    slot = {r: i for i, r in enumerate(free)}
    x0 = np.array([v for r in free for v in poses[r]], dtype=np.float64)
    blocks: list[
        tuple[str, str, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    ] = []
    for (a, b), m in used:
        assert m.best is not None
        if m.best.count == 0:  # a grid-only match pulls through points placed by its pose
            pb = _pose_anchors()
            pa = transform_points(m.best.pose, pb)
            blocks.append((a, b, pa, pb, np.ones(pb.shape[0])))
            continue
        blocks.append((a, b, features[a].xy[m.best.a], features[b].xy[m.best.b], m.best.weights))

    def pose_of(x: NDArray[np.float64], robot: str) -> Pose:
        if robot == root:
            return (0.0, 0.0, 0.0)
        k = 3 * slot[robot]
        return (float(x[k]), float(x[k + 1]), float(x[k + 2]))

    def residuals(x: NDArray[np.float64]) -> NDArray[np.float64]:
        parts = []
        for a, b, pa, pb, w in blocks:
            d = transform_points(pose_of(x, a), pa) - transform_points(pose_of(x, b), pb)
            parts.append((d * np.sqrt(w)[:, None]).ravel())
        return np.concatenate(parts)

    # Each residual depends on the two robots' poses only: a sparse Jacobian keeps the
    # trust-region steps cheap (lsmr) when many robots share a component.
    sparsity = lil_matrix((sum(2 * b[2].shape[0] for b in blocks), x0.size), dtype=np.int8)
    row = 0
    for a, b, pa, _, _ in blocks:
        rows = slice(row, row + 2 * pa.shape[0])
        for robot in (a, b):
            if robot != root:
                k = 3 * slot[robot]
                sparsity[rows, k : k + 3] = 1
        row += 2 * pa.shape[0]
    solution = least_squares(
        residuals, x0, method="trf", loss="soft_l1", f_scale=0.5, jac_sparsity=sparsity
    )
    out = {root: (0.0, 0.0, 0.0)}
    for r in free:
        x, y, t = pose_of(solution.x, r)
        out[r] = (x, y, math.remainder(t, 2 * math.pi))
    return out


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
        for a, b in itertools.combinations(sorted(members), 2):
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


def anchor_robots(
    robot_ids: Sequence[str],
    matches: Mapping[tuple[str, str], PairMatch],
    features: Mapping[str, MapFeatures],
    previous_roots: Sequence[str] = (),
    config: MergeConfig | None = None,
) -> Anchoring:
    """Group robots into components of accepted matches and place each robot's frame.

    Every robot joins its component through its best-supported match (a maximum-evidence
    spanning tree from the root); when a component has more accepted matches than a tree
    needs, all poses are refined jointly, and a match the joint solution contradicts by
    more than 1.5 m (median anchor distance) is dropped and the component recomputed.
    Pairs joined only through others are then verified at their chained pose and, where
    they agree, added before a last joint refinement (:func:`_confirm_chained`).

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

    Returns
    -------
    Anchoring
    """
    config = config or MergeConfig()
    edges = {k: m for k, m in matches.items() if m.accepted and m.best is not None}
    confirmations: set[tuple[str, str]] = set()  # edges that only confirm chained poses
    dropped: list[tuple[str, str]] = []
    previous_main = previous_roots[0] if previous_roots else None
    confirmed = False
    for _ in range(config.anchoring.max_pruning_rounds + 1):
        # Components and the spanning tree come from accepted matches only; confirmations
        # join the joint refinement and the fusion, never the tree.
        accepted = {k: m for k, m in edges.items() if k not in confirmations}
        graph = nx.Graph()
        graph.add_nodes_from(sorted(robot_ids))
        graph.add_edges_from(accepted)
        components = _ordered_components(graph, previous_main)
        where = {r: i for i, members in enumerate(components) for r in members}
        for key in [k for k in confirmations if where[k[0]] != where[k[1]]]:
            confirmations.discard(key)
            del edges[key]
        roots: list[str] = []
        poses: dict[str, Pose] = {}
        parent: dict[str, str | None] = {}
        for members in components:
            root = next((r for r in previous_roots if r in members), members[0])
            roots.append(root)
            chained, up = _chain(members, root, accepted)
            poses.update(_refine(members, root, chained, edges, features))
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
    return Anchoring(components, roots, poses, parent, edges, dropped)
