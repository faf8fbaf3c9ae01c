"""merge_maps: every robot's latest map in, one merged map (and grid) out."""

from __future__ import annotations

import hashlib
import itertools
import time
from collections.abc import Hashable, MutableMapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from cachetools import LRUCache

from merging.anchoring import Anchoring, GroupAnchoring, anchor_robots, anchoring_key
from merging.combine import combine_match
from merging.config import CacheConfig, MergeConfig
from merging.errors import MergeDeadlineError, MergingError
from merging.features import MapFeatures, map_features
from merging.fusion import fuse_graphs
from merging.grid_overlay import OverlayLayer, fuse_grids_with_layers
from merging.grid_registration import (
    GridMatch,
    GridRegistrationConfig,
    PreparedGrid,
    match_prepared,
    prepare_grid,
    reverify_prepared,
    walls_at,
)
from merging.pairwise import PairMatch, match_pair, revalidate
from merging.topology.graph_from_grid import graph_from_grid
from schemas import (
    MAX_ROBOTS_PER_SPACE,
    Component,
    Correspondence,
    MergedLink,
    MergedMap,
    MergedNode,
    OccupancyGrid,
    Pose2D,
    ReasonCode,
    RobotMap,
    RobotStatus,
)
from schemas.geometry import Pose, compose, invert

__all__ = [
    "CachedMatch",
    "MatchCache",
    "MergeResult",
    "MergeState",
    "grid_key",
    "merge_maps",
    "with_derived_topology",
]


@dataclass(frozen=True)
class CachedMatch:
    """One pair's last result, kept between merges in a :data:`MatchCache`.

    Attributes
    ----------
    seq_a, seq_b : int
        The seqs of the two maps it was computed for.
    searched_sizes : (int, int)
        The two maps' node counts when the full search last ran.
    match : PairMatch
        The final decision (landmarks and grids combined).
    grid : GridMatch or None
        The grid registration of the two maps at these seqs (None without two grids),
        reused while neither grid changes.
    grid_keys : (str, str) or None
        Digests of the two grids and heading references it was registered for
        (:func:`grid_key`): a robot that posts a new graph over the same grid is not
        registered against every other robot's grid again.
    content_keys : (str, str) or None
        Digests of all the pair's decision reads of the two maps (landmark positions,
        kinds, exits and links: :func:`merging.anchoring.anchoring_key`; and the grid):
        a new seq that changed only detection or visit counters or the trajectory keeps
        the result without re-verifying it.
    landmarks : PairMatch or None
        The landmark decision before the grids were combined with it (None when it is
        ``match``): a refused pair kept while its maps have not grown is combined with
        its grids again from this, not from the combined decision.
    grid_known : (int, int) or None
        Known cells of the two grids when they were last searched (not re-checked):
        while neither grid has grown by ``CacheConfig.regrow_share`` since, a grid that
        changed is re-checked at the last grid pose (:func:`merging.grid_registration.
        reverify_prepared`) or, refused, stays refused, instead of being searched again.
    """

    seq_a: int
    seq_b: int
    searched_sizes: tuple[int, int]
    match: PairMatch
    grid: GridMatch | None = None
    grid_keys: tuple[str, str] | None = None
    content_keys: tuple[str, str] | None = None
    landmarks: PairMatch | None = None
    grid_known: tuple[int, int] | None = None


MatchCache = MutableMapping[tuple[str, str], CachedMatch]
"""Pairwise results keyed (robot_a, robot_b), owned by the caller (a ``dict`` will do).

With it, a merge reuses the last result the way Dedeoglu et al.'s (1999) robots keep their maps:
unchanged pairs are not matched again (nor pairs whose new seqs changed nothing the
decision reads: ``CachedMatch.content_keys``); a pair that was merged is re-verified at its
last pose (every decision rule checked again) and searched again only if that fails or
a map has grown by a quarter (at least four nodes: ``CacheConfig``) since its last full
search; a pair that was refused is searched again only after such growth. Keep one
cache per MergeConfig and space.
"""


@dataclass(frozen=True)
class MergeState:
    """What one merge leaves for the next merge of the same space (``merge_maps(state=)``).

    Keep it next to the :data:`MatchCache` (one per MergeConfig and space); without it,
    or after a restart, the next merge computes everything, with the same result.

    Attributes
    ----------
    anchoring : dict of hashable to GroupAnchoring
        Each group's anchoring by everything it depends on
        (:attr:`merging.anchoring.Anchoring.groups`): groups the last post did not touch
        are not solved again.
    layers : dict of str to OverlayLayer
        Each component-0 robot's grid resampled onto the overlay lattice
        (:class:`merging.grid_overlay.OverlayLayer`): reused while its grid and pose are
        unchanged, so one robot's change re-samples its own footprint only.
    features : dict of str to (RobotMap, MapFeatures)
        Each robot's map object and its features: reused when the next merge is given
        the very same object (the service hands unchanged maps over as the same parsed
        object), not an equal one.
    fusion : dict of hashable to (list of MergedNode, list of MergedLink)
        Each group's fused graph by its anchoring key, component indices and map
        objects: a group the post did not touch is not fused again.
    """

    anchoring: dict[Hashable, GroupAnchoring] = field(default_factory=dict)
    layers: dict[str, OverlayLayer] = field(default_factory=dict)
    features: dict[str, tuple[RobotMap, MapFeatures]] = field(default_factory=dict)
    fusion: dict[Hashable, tuple[list[MergedNode], list[MergedLink]]] = field(default_factory=dict)


@dataclass
class MergeResult:
    """The output of :func:`merge_maps`.

    Attributes
    ----------
    merged : MergedMap
        Robots, components, fused nodes and links.
    grid : OccupancyGrid or None
        The overlay of component 0's grids in frame ``merged``; None when no robot there
        sent a grid.
    poses : dict of str to Pose2D
        Pose of each robot's frame in its component's frame.
    matches : dict of (str, str) to PairMatch
        Every pairwise result, accepted or not (for diagnostics and benchmarks).
    state : MergeState
        What the next merge of these robots can reuse (``merge_maps(state=...)``).
    """

    merged: MergedMap
    grid: OccupancyGrid | None = None
    poses: dict[str, Pose2D] = field(default_factory=dict)
    matches: dict[tuple[str, str], PairMatch] = field(default_factory=dict)
    state: MergeState = field(default_factory=MergeState)


def with_derived_topology(robot_map: RobotMap) -> RobotMap:
    """A robot that sent a grid and no graph gets the graph of its grid.

    After Thrun and Bücken 1996, Bahrman et al. and the CRS report (docs/topology.md).

    Derived when ``topology_source`` is ``grid``, or ``auto`` with no nodes; never for
    ``robot`` (a mapping robot's own graph, even while it is still empty).

    Parameters
    ----------
    robot_map : RobotMap

    Returns
    -------
    RobotMap
        The same map when it has nodes or no grid (or a grid with no usable free space
        yet); otherwise a copy whose nodes and links come from
        :func:`merging.topology.graph_from_grid.graph_from_grid`.
    """
    if robot_map.topology_source == "robot" or robot_map.grid is None:
        return robot_map
    if robot_map.topology_source == "auto" and robot_map.nodes:
        return robot_map
    try:
        nodes, links = graph_from_grid(robot_map.grid)
    except MergingError:
        # A robot that has just started may show no free space yet: it has no
        # landmarks for now, and the other robots still merge.
        return robot_map
    return robot_map.model_copy(update={"nodes": nodes, "links": links})


def _previous_poses(previous: MergedMap | None) -> tuple[dict[str, tuple[int, Pose]], list[str]]:
    if previous is None:
        return {}, []
    poses = {
        r.robot_id: (r.component, (r.pose.x, r.pose.y, r.pose.theta))
        for r in previous.robots
        if r.pose is not None
    }
    return poses, [c.root_robot_id for c in previous.components]


def _warm_start(a: str, b: str, poses: dict[str, tuple[int, Pose]]) -> Pose | None:
    """The previous pose of B in A's frame, when both were in one component."""
    if a in poses and b in poses and poses[a][0] == poses[b][0]:
        return compose(invert(poses[a][1]), poses[b][1])
    return None


def grid_key(robot_map: RobotMap) -> str:
    """What a pair's grid registration depends on in one map: its grid and heading reference.

    Parameters
    ----------
    robot_map : RobotMap

    Returns
    -------
    str
        32 hex digits (BLAKE2b of the grid's cells, size, resolution and origin), or ``""``
        without a grid.
    """
    grid = robot_map.grid
    if grid is None:
        return ""
    digest = hashlib.blake2b(digest_size=16)
    o = grid.origin
    digest.update(
        f"{robot_map.heading_reference}|{grid.width}|{grid.height}|{grid.resolution!r}|"
        f"{o.x!r}|{o.y!r}|{o.theta!r}|".encode()
    )
    digest.update(grid.data.encode())
    return digest.hexdigest()


def _known_cells(robot_map: RobotMap) -> int:
    """Known cells of a map's grid (0 without one)."""
    grid = robot_map.grid
    return int(np.count_nonzero(grid.to_array() >= 0)) if grid is not None else 0


def _grid_grown(before: tuple[int, int], now: tuple[int, int], config: CacheConfig) -> bool:
    """Whether either grid's known area grew by ``regrow_share`` since its last search."""
    return any(n - b > config.regrow_share * b for b, n in zip(before, now, strict=True))


def _grown(before: tuple[int, int], now: tuple[int, int], config: CacheConfig) -> bool:
    """Whether either map grew enough since the last full search to search again."""
    return any(
        n - b >= max(config.regrow_nodes, config.regrow_share * b)
        for b, n in zip(before, now, strict=True)
    )


_PREPARED_GRIDS = 4
"""Prepared grids kept while one merge walks its pairs (see :func:`_pairwise`)."""


def _pairwise(
    maps: Sequence[RobotMap],
    features: dict[str, MapFeatures],
    config: MergeConfig,
    previous: dict[str, tuple[int, Pose]],
    cache: MatchCache | None,
    grid_config: GridRegistrationConfig,
    deadline: float | None = None,
) -> dict[tuple[str, str], PairMatch]:
    out: dict[tuple[str, str], PairMatch] = {}
    total = len(maps) * (len(maps) - 1) // 2

    def on_time() -> None:
        """Before a search: past the deadline, stop (the pairs so far are cached)."""
        if deadline is not None and time.monotonic() > deadline:
            raise MergeDeadlineError(len(out), total)

    keys = {m.robot_id: grid_key(m) for m in maps} if cache is not None else {}
    # what a pair's decision reads of each map: its landmarks and links, and its grid
    content = (
        {r: f"{anchoring_key(features[r])}:{keys[r]}" for r in keys} if cache is not None else {}
    )
    # each grid prepared (cropped, pooled, distance fields) once per merge where pairs
    # follow each other: combinations() keeps the first robot of a row for the whole row,
    # so a few entries suffice and memory stays bounded in a large space
    prepared: LRUCache[str, PreparedGrid | None] = LRUCache(maxsize=_PREPARED_GRIDS)

    def prepare(robot_map: RobotMap) -> PreparedGrid | None:
        rid = robot_map.robot_id
        if rid not in prepared:
            assert robot_map.grid is not None
            prepared[rid] = prepare_grid(robot_map.grid, grid_config)
        return prepared[rid]

    cells: dict[str, int] = {}

    def known(robot_map: RobotMap) -> int:
        rid = robot_map.robot_id
        if rid not in cells:
            cells[rid] = _known_cells(robot_map)
        return cells[rid]

    def register(
        entry: CachedMatch | None,
        pa: PreparedGrid,
        pb: PreparedGrid,
        now: tuple[int, int],
        compass: bool,
    ) -> tuple[GridMatch, tuple[int, int]]:
        """The grid match of two grids at least one of which changed since ``entry``: the
        last one kept (refused) or re-checked at its pose (accepted) while neither grid
        has grown much since its last search, else a new search."""
        if (
            entry is not None
            and entry.grid is not None
            and entry.grid_known is not None
            and not _grid_grown(entry.grid_known, now, config.cache)
        ):
            if not entry.grid.accepted:
                return entry.grid, entry.grid_known
            again = reverify_prepared(pa, pb, entry.grid, grid_config)
            if again is not None:
                return again, entry.grid_known
        on_time()  # a search
        return match_prepared(pa, pb, grid_config, compass=compass), now

    for ma, mb in itertools.combinations(maps, 2):
        a, b = ma.robot_id, mb.robot_id
        sizes = (features[a].size, features[b].size)
        entry = cache.get((a, b)) if cache is not None else None
        match: PairMatch | None = None
        grid: GridMatch | None = None
        known_grid: GridMatch | None = None  # a registration of these very grids
        landmarks: PairMatch | None = None  # the landmark decision, before the grids
        grid_known = entry.grid_known if entry is not None else None
        searched = sizes
        pair_keys = (keys[a], keys[b]) if cache is not None else None
        pair_content = (content[a], content[b]) if cache is not None else None
        if entry is not None:
            searched = entry.searched_sizes
            if entry.grid is not None and entry.grid_keys == pair_keys:
                known_grid = entry.grid
            if (entry.seq_a, entry.seq_b) == (ma.seq, mb.seq) or (
                entry.content_keys is not None and entry.content_keys == pair_content
            ):  # the same maps, or maps whose new seqs changed only counters or the path
                match, grid, landmarks = entry.match, entry.grid, entry.landmarks
            elif not _grown(entry.searched_sizes, sizes, config.cache):
                if entry.match.accepted:
                    # the features carry each grid's wall layers, built once per merge
                    match = revalidate(features[a], features[b], entry.match, config)
                else:
                    match = entry.landmarks if entry.landmarks is not None else entry.match
        if match is None:
            on_time()
            match = match_pair(
                features[a],
                features[b],
                config,
                warm_start=_warm_start(a, b, previous),
            )
            searched = sizes
        if grid is None:  # landmarks and grids decide together (merging.combine)
            landmarks = match
            compass = ma.heading_reference == "compass" and mb.heading_reference == "compass"
            if known_grid is None and ma.grid is not None and mb.grid is not None:
                pa, pb = prepare(ma), prepare(mb)
                if pa is not None and pb is not None:
                    known_grid, grid_known = register(
                        entry, pa, pb, (known(ma), known(mb)), compass
                    )
            # the grid path's wall tests at an accepted landmark transform, for robots
            # whose grid is their map (their graphs derived from it): the free-share
            # veto is calibrated on such grids (laser, floor plans), not on a sonar
            # robot's or a drawn grid, whose true transforms put 26-53 % of the walls
            # in free space (tests/merging/test_incremental.py's fleet)
            walls = None
            if (
                ma.topology_source == "grid"
                and mb.topology_source == "grid"
                and match.accepted
                and match.pose is not None
                and known_grid is not None
                and not known_grid.accepted
                and known_grid.background is not None
            ):  # a registration of these grids exists, so both maps carry one
                pa, pb = prepare(ma), prepare(mb)
                if pa is not None and pb is not None:
                    walls = walls_at(pa, pb, match.pose, known_grid.background, grid_config)
            match, grid = combine_match(
                match,
                ma.grid,
                mb.grid,
                grid_config,
                compass=compass,
                grid_match=known_grid,
                landmark_walls=walls,
            )
        out[(a, b)] = match
        if cache is not None:
            cache[(a, b)] = CachedMatch(
                ma.seq,
                mb.seq,
                searched,
                match,
                grid,
                pair_keys,
                pair_content,
                landmarks if landmarks is not match else None,
                grid_known,
            )
    return out


def _best_matches(matches: dict[tuple[str, str], PairMatch]) -> dict[str, PairMatch]:
    """Each robot's match with the most evidence (the first of equals), in one pass."""
    best: dict[str, PairMatch] = {}
    most: dict[str, float] = {}
    for key, match in matches.items():
        evidence = match.best.evidence if match.best else float("-inf")
        for rid in key:
            if rid not in best or evidence > most[rid]:
                best[rid], most[rid] = match, evidence
    return best


def _status(
    robot_map: RobotMap,
    anchoring: Anchoring,
    best_of: dict[str, PairMatch],
    features: dict[str, MapFeatures],
) -> RobotStatus:
    rid = robot_map.robot_id
    component = anchoring.component_of(rid)
    x, y, theta = anchoring.poses[rid]
    parent = anchoring.parent.get(rid)
    anchors: list[Correspondence] = []
    if parent is None:
        best = best_of.get(rid)
        if len(anchoring.components[component]) > 1:
            code = ReasonCode.ROOT
            reason = "root: its frame is the component's frame"
        elif best is None:
            code = ReasonCode.ALONE
            reason = "the only robot so far"
        else:
            other = best.robot_b if best.robot_a == rid else best.robot_a
            if best.refusal is None:
                # accepted alone, then dropped: the joint poses contradicted it
                code = ReasonCode.CHAIN_INCONSISTENT
                words = f"accepted alone ({best.reason}), but the other matches place it elsewhere"
            else:
                code = ReasonCode.of_refusal(best.refusal)
                words = best.reason
            reason = f"not merged yet; best candidate {other}: {words}"
        confidence = 1.0 if component == 0 or len(anchoring.components[component]) > 1 else 0.0
    else:
        key = (parent, rid) if (parent, rid) in anchoring.edges else (rid, parent)
        match = anchoring.edges[key]
        assert match.best is not None
        mine_is_b = key[1] == rid
        own_idx = match.best.b if mine_is_b else match.best.a
        other_idx = match.best.a if mine_is_b else match.best.b
        for i, j, r in zip(
            own_idx.tolist(), other_idx.tolist(), match.best.residuals.tolist(), strict=True
        ):
            anchors.append(
                Correspondence(
                    node_id=features[rid].ids[i],
                    other_robot_id=parent,
                    other_node_id=features[parent].ids[j],
                    residual_m=float(r),
                )
            )
        code = ReasonCode.ANCHORED
        reason = f"anchored to {parent}: {match.reason}"
        confidence = match.confidence
    return RobotStatus(
        robot_id=rid,
        seq=robot_map.seq,
        component=component,
        anchored=component == 0,
        pose=Pose2D(x=x, y=y, theta=theta),
        confidence=confidence,
        anchored_to=parent,
        anchors=anchors,
        reason=reason,
        reason_code=code,
    )


FusedGroup = tuple[list[MergedNode], list[MergedLink]]
"""One group's merged nodes and links (:func:`merging.fusion.fuse_graphs` on its robots)."""


def _fuse_by_group(
    by_id: dict[str, RobotMap],
    features: dict[str, MapFeatures],
    anchoring: Anchoring,
    config: MergeConfig,
    state: MergeState | None,
) -> tuple[list[MergedNode], list[MergedLink], dict[Hashable, FusedGroup]]:
    """The merged graph, fused group by group; a group whose anchoring, component indices
    and map objects are those of the last merge is taken from ``state``.

    Robots of different groups share no kept match and no link, so fusing each group on
    its own and sorting the union gives what one fusion of all robots gives.
    """
    last = state.fusion if state is not None else {}
    fused: dict[Hashable, FusedGroup] = {}
    nodes: list[MergedNode] = []
    links: list[MergedLink] = []
    for key, part in anchoring.groups.items():
        members = [r for component in part.components for r in component]
        where = tuple(anchoring.component_of(component[0]) for component in part.components)
        # the map objects themselves: their counters and links are fused too
        fusion_key = (key, where, tuple(id(by_id[r]) for r in members))
        done = last.get(fusion_key)
        if done is None:
            view = Anchoring(
                anchoring.components,
                anchoring.roots,
                anchoring.poses,
                anchoring.parent,
                {k: anchoring.edges[k] for k in part.edges},
            )
            done = fuse_graphs(
                {r: by_id[r] for r in members},
                features,
                view,
                config.candidates.exit_tolerance,
                config.verification.max_match_radius,
            )
        fused[fusion_key] = done
        nodes.extend(done[0])
        links.extend(done[1])
    nodes.sort(key=lambda n: n.id)
    links.sort(key=lambda link: (link.source, link.target))
    return nodes, links, fused


def merge_maps(
    maps: Sequence[RobotMap],
    *,
    previous: MergedMap | None = None,
    config: MergeConfig | None = None,
    version: int = 0,
    stamp: float = 0.0,
    cache: MatchCache | None = None,
    grid_config: GridRegistrationConfig | None = None,
    state: MergeState | None = None,
    deadline: float | None = None,
) -> MergeResult:
    """Merge every robot's latest map.

    Each pair of robots is matched (:func:`merging.pairwise.match_pair`); accepted
    matches join robots into components whose frames are their roots' frames
    (:func:`merging.anchoring.anchor_robots`); the graphs are fused
    (:func:`merging.fusion.fuse_graphs`) and component 0's grids overlaid in log-odds
    (:func:`merging.grid_overlay.fuse_grids`). A robot that sent only a grid is given
    the graph of its grid first (:func:`with_derived_topology`).

    Without ``cache`` the result is deterministic for the same maps. With ``previous``,
    the last roots stay roots (the merged frame does not jump) and the last relative
    poses are verified first (warm start); with ``cache`` the last pairwise results are
    reused as :data:`MatchCache` describes, so a merge after one robot posted costs little.
    With ``state`` (the last result's :attr:`MergeResult.state`), the anchoring of every
    group of robots whose maps and accepted matches are unchanged, and the overlay layer
    of every grid whose pose is unchanged, are taken from it instead of being computed
    again: the result is the one a merge without ``state`` gives (tests/merging/
    test_incremental.py), at a cost that grows with the posting robot's group rather
    than with the fleet.

    Parameters
    ----------
    maps : sequence of RobotMap
        One map per robot; robot ids must be unique.
    previous : MergedMap, optional
        The last result.
    config : MergeConfig, optional
    version : int
        Version number written into the result.
    stamp : float
        Unix time written into the result, seconds.
    cache : MatchCache, optional
    grid_config : GridRegistrationConfig, optional
        Settings of the grid path (:func:`merging.grid_registration.match_grids`): every
        pair whose maps both carry grids is registered on the grids too, and the two
        decisions are combined by :func:`merging.combine.combine_match`.
    state : MergeState, optional
        The last merge's state (same space, same ``config``).
    deadline : float, optional
        A ``time.monotonic()`` value, s: no new pair search (landmarks or grids) starts
        after it, and :class:`merging.errors.MergeDeadlineError` is raised instead. With
        ``cache``, the pairs matched before it are kept there, so a long first merge of
        many robots progresses over several calls rather than starting again each time.

    Returns
    -------
    MergeResult

    Raises
    ------
    MergingError
        When robot ids repeat or there are more than ``MAX_ROBOTS_PER_SPACE`` robots.
    MergeDeadlineError
        When ``deadline`` passed before every pair was matched.
    """
    config = config or MergeConfig()
    ordered = sorted(maps, key=lambda m: m.robot_id)
    ids = [m.robot_id for m in ordered]
    if len(set(ids)) != len(ids):
        repeated = sorted({r for r in ids if ids.count(r) > 1})
        raise MergingError(f"robot ids must be unique; repeated: {', '.join(repeated)}")
    if len(ids) > MAX_ROBOTS_PER_SPACE:
        raise MergingError(f"{len(ids)} robots; at most {MAX_ROBOTS_PER_SPACE} can be merged")
    ordered = [with_derived_topology(m) for m in ordered]
    by_id = {m.robot_id: m for m in ordered}
    # a map object seen by the last merge has the features computed then
    known = state.features if state is not None else {}
    features = {
        m.robot_id: (
            known[m.robot_id][1]
            if m.robot_id in known and known[m.robot_id][0] is m
            else map_features(m)
        )
        for m in ordered
    }
    previous_poses, previous_roots = _previous_poses(previous)
    grid_config = grid_config or GridRegistrationConfig()
    matches = _pairwise(ordered, features, config, previous_poses, cache, grid_config, deadline)
    anchoring = anchor_robots(
        ids,
        matches,
        features,
        previous_roots,
        config,
        memo=state.anchoring if state is not None else {},
    )
    nodes, links, fused = _fuse_by_group(by_id, features, anchoring, config, state)
    components = [
        Component(
            index=i,
            frame_id="merged" if i == 0 else f"merged/{i}",
            root_robot_id=anchoring.roots[i],
            robot_ids=members,
        )
        for i, members in enumerate(anchoring.components)
    ]
    best_of = _best_matches(matches)
    statuses = [_status(m, anchoring, best_of, features) for m in ordered]
    grid = None
    kept_layers: dict[str, OverlayLayer] = {}
    if components:
        layers: list[tuple[OccupancyGrid, Pose]] = []
        owners: list[str] = []
        for r in anchoring.components[0]:
            robot_grid = by_id[r].grid
            if robot_grid is not None:
                layers.append((robot_grid, anchoring.poses[r]))
                owners.append(r)
        last = state.layers if state is not None else {}
        grid, resampled = fuse_grids_with_layers(
            layers, max_cells=config.fusion.max_output_cells, reuse=[last.get(r) for r in owners]
        )
        kept_layers = {r: layer for r, layer in zip(owners, resampled, strict=True) if layer}
    merged = MergedMap(
        version=version,
        stamp=stamp,
        robots=statuses,
        components=components,
        nodes=nodes,
        links=links,
    )
    poses = {r: Pose2D(x=p[0], y=p[1], theta=p[2]) for r, p in anchoring.poses.items()}
    return MergeResult(
        merged=merged,
        grid=grid,
        poses=poses,
        matches=matches,
        state=MergeState(
            anchoring.groups,
            kept_layers,
            {m.robot_id: (m, features[m.robot_id]) for m in ordered},
            fused,
        ),
    )
