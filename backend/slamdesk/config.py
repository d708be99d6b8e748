"""The one configuration model. Every run records the config it used (job.config, report.json)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import InputError


# The flat [slam] keys of configs written before the sections: old name -> (section, name).
LEGACY_SLAM_KEYS: dict[str, tuple[str, str]] = {
    "particles": ("filter", "particles"), "update_min_translation": ("filter", "update_min_translation"),
    "update_min_rotation_deg": ("filter", "update_min_rotation_deg"),
    "resample_threshold": ("filter", "resample_threshold"), "filter_tile_size": ("filter", "tile_size"),
    "filter_memory_mib": ("filter", "memory_mib"), "srr": ("filter", "srr"), "srt": ("filter", "srt"),
    "str_": ("filter", "str_"), "stt": ("filter", "stt"), "motion_floor_xy": ("filter", "motion_floor_xy"),
    "motion_floor_theta_deg": ("filter", "motion_floor_theta_deg"),
    "observation_gain": ("filter", "observation_gain"), "rescue_window_m": ("filter", "rescue_window_m"),
    "rescue_window_deg": ("filter", "rescue_window_deg"), "rescue_kernel": ("filter", "rescue_kernel"),
    "proposal_step_xy": ("filter", "proposal_step_xy"),
    "proposal_step_theta_deg": ("filter", "proposal_step_theta_deg"),
    "proposal_spread_wheels": ("filter", "proposal_spread_wheels"),
    "weak_axis_from_odometry": ("filter", "weak_axis_from_odometry"),
    "match_max_beams": ("matching", "max_beams"), "match_linear_step": ("matching", "linear_step"),
    "match_angular_step": ("matching", "angular_step"), "match_iterations": ("matching", "iterations"),
    "match_gauss_newton": ("matching", "gauss_newton"),
    "match_gauss_newton_after": ("matching", "gauss_newton_after"),
    "refine_gauss_newton": ("matching", "finished_map_gauss_newton"),
    "occupied_threshold": ("matching", "occupied_threshold"), "score_sigma_cells": ("matching", "score_sigma_cells"),
    "likelihood_sigma": ("matching", "likelihood_sigma"), "null_distance": ("matching", "null_distance"),
    "min_matched_fraction": ("matching", "min_matched_fraction"),
    "weak_information": ("matching", "weak_information"),
    "lo_local_map_scans": ("lidar_odometry", "local_map_scans"),
    "lo_integrate_translation": ("lidar_odometry", "integrate_translation"),
    "lo_integrate_rotation_deg": ("lidar_odometry", "integrate_rotation_deg"),
    "lo_good_match_fraction": ("lidar_odometry", "good_match_fraction"),
    "lo_search_window": ("lidar_odometry", "search_window"),
    "lo_search_window_deg": ("lidar_odometry", "search_window_deg"),
    "lo_coarse_kernel": ("lidar_odometry", "coarse_kernel"), "lo_search_gain": ("lidar_odometry", "search_gain"),
    "lo_restart_after": ("lidar_odometry", "restart_after"), "lo_max_speed": ("lidar_odometry", "max_speed"),
    "lo_max_turn_rate_deg": ("lidar_odometry", "max_turn_rate_deg"),
    "match_min_incidence_deg": ("lidar_odometry", "min_incidence_deg"),
    "lo_weak_direction_ratio": ("lidar_odometry", "weak_direction_ratio"),
    "weak_axis_from_prediction": ("lidar_odometry", "weak_axis_from_prediction"),
    "lo_velocity_window_s": ("lidar_odometry", "velocity_window_s"),
    "lo_hold_min_scans": ("lidar_odometry", "hold_min_scans"),
    "doubt_failed_fraction": ("uncertainty", "failed_fraction"), "doubt_spread_m": ("uncertainty", "spread_m"),
    "doubt_window_m": ("uncertainty", "spread_window_m"), "weak_min_length_m": ("uncertainty", "min_length_m"),
    "weak_merge_gap_m": ("uncertainty", "merge_gap_m"),
    "refine_scans": ("refinement", "enabled"), "refine_min_matched": ("refinement", "min_matched"),
    "refine_max_shift": ("refinement", "max_shift"), "refine_max_turn_deg": ("refinement", "max_turn_deg"),
    "rerefine_min_shift": ("refinement", "rerefine_min_shift"),
    "rerefine_min_turn_deg": ("refinement", "rerefine_min_turn_deg"),
    "node_min_translation": ("keyframes", "min_translation"),
    "node_min_rotation_deg": ("keyframes", "min_rotation_deg"), "edge_source": ("keyframes", "edge_source"),
    "edges_with_wheels": ("keyframes", "edges_with_wheels"),
    "wheels_max_disagreement": ("keyframes", "wheels_max_disagreement"),
    "edge_window_m": ("keyframes", "edge_window_m"), "edge_max_disagreement": ("keyframes", "edge_max_disagreement"),
    "odom_sigma_xy_base": ("keyframes", "odom_sigma_xy_base"),
    "odom_sigma_xy_per_m": ("keyframes", "odom_sigma_xy_per_m"),
    "odom_sigma_theta_base_deg": ("keyframes", "odom_sigma_theta_base_deg"),
    "odom_sigma_theta_per_rad": ("keyframes", "odom_sigma_theta_per_rad"),
    "weak_edge_sigma_per_m": ("keyframes", "weak_edge_sigma_per_m"),
}


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid")

    def updated(self, changes: dict[str, Any]) -> Self:
        """A copy with `changes` made and checked as a file's would be: {"name": value}, or
        {"section.name": value} for a field of one of its sections (model_copy checks nothing)."""
        data = self.model_dump()
        for key, value in changes.items():
            *path, name = key.split(".")
            part = data
            for p in path:
                if not isinstance(part.get(p), dict):
                    raise ValueError(f"{type(self).__name__} has no section {key.rsplit('.', 1)[0]!r}")
                part = part[p]
            if name not in part:
                raise ValueError(f"{type(self).__name__} has no field {key!r}")
            part[name] = value
        return self.model_validate(data)


class FilterConfig(_Section):
    """[slam.filter]: the Rao-Blackwellised particle filter (slam/rbpf.py): its particles, updates,
    motion model, proposal and the search that rescues a failed match."""

    particles: int = Field(30, ge=1)
    update_min_translation: float = Field(0.5, gt=0, description="filter update after this many metres")
    update_min_rotation_deg: float = Field(15.0, gt=0, description="... or after this many degrees of turn")
    resample_threshold: float = Field(0.5, gt=0, le=1, description="resample when N_eff < this x particles")
    tile_size: int = Field(32, gt=0, description="n of the filter's copy-on-write n x n tiles")
    memory_mib: float = Field(
        512.0, gt=0, description="MiB of the particles' map tiles kept in memory: beyond it, the tiles out of "
        "every particle's reach go to a temporary file and come back where the rig returns (the poses are the "
        "same; what grows with a survey's length goes to disk: docs/speed.md)")
    # GMapping's odometry noise model (srr, srt, str, stt) and a floor
    srr: float = 0.1
    srt: float = 0.2
    str_: float = 0.1
    stt: float = 0.2
    motion_floor_xy: float = 0.01
    motion_floor_theta_deg: float = 0.5
    observation_gain: float = Field(3.0, gt=0, description="weights use loglik / (gain x particles)")
    rescue_window_m: float = Field(0.5, ge=0, description="a failed match is searched this far around the "
                                   "prediction (0: sample the motion model instead)")
    rescue_window_deg: float = Field(10.0, gt=0)
    rescue_kernel: int = Field(2, ge=1, description="cells each side of the rescue search's coarse window")
    check_max_speed_ratio: float = Field(
        2.0, ge=0, description="wheel odometry checked against LiDAR odometry: an update over which LiDAR "
        "odometry moved more than this many times the wheels' motion or their top speed, whichever is more "
        "(rbpf.wheels_top_step), is matched from the wheels alone: LiDAR odometry slid, faster than the rig ever "
        "moves (tuning world 2: 53 cm in 0.13 s, turning on the spot, docs/slam.md); 0: never")
    proposal_step_xy: float = 0.01
    proposal_step_theta_deg: float = 0.3
    proposal_spread_wheels: float = Field(
        0.2, ge=0, description="with wheel odometry as the motion, particles are drawn with this share of the "
        "proposal's standard deviation (docs/slam.md)")
    chords_with_wheels: bool = Field(
        False, description="with wheel odometry as the motion, the particles' maps join neighbouring hits along "
        "their chord too (matching.chord_min_incidence_deg). Off: the wheels hold the motion along a corridor where "
        "the chords let a far, sparsely hit wall do it, and the chords cost accuracy elsewhere (generated worlds "
        "1006 and 1008: docs/slam.md, \"Far walls\")")
    weak_axis_from_odometry: bool = Field(
        True, description="along the direction a scan leaves unfixed (matching.weak_information) the filter keeps "
        "the motion source's motion (the wheels', in its check against LiDAR odometry too; or LiDAR odometry's, "
        "which holds the walk's velocity there) in every particle's match (a match slides there, towards where "
        "the map's scans were taken)")


class MatchConfig(_Section):
    """[slam.matching]: scan matching against a likelihood field (slam/matcher.py, slam/kernels.py),
    as the filter, LiDAR odometry, the refinement and the loops' checks do it."""

    max_beams: int = Field(180, gt=0, description="beams used for matching (evenly subsampled)")
    smooth_ranges: bool = Field(
        False, description="each matched beam's range read off the line fitted to it and its neighbours on "
        "the same surface, as many each side as half the beams the subsampling to max_beams skips: the range "
        "noise of the beams left out averaged in (kernels.smooth_ranges; no change where every beam is matched)")
    linear_step: float = 0.05
    angular_step: float = 0.05
    iterations: int = Field(5, ge=0, description="the hill climb halves its steps this many times")
    gauss_newton: int = Field(0, ge=0, description="Gauss-Newton steps that finish the filter's and LiDAR "
                              "odometry's matches after gauss_newton_after halvings of the climb (0: the "
                              "climb alone; faster, and less accurate on the generated worlds: docs/speed.md)")
    gauss_newton_after: int = Field(1, ge=0, description="halvings the climb makes before Gauss-Newton "
                                    "takes over (1: the 5 and 2.5 cm steps find the basin)")
    finished_map_gauss_newton: int = Field(
        0, ge=0, description="the same for the matches against a finished map: every scan's refinement after "
        "the graph, a loop's match (0: the climb alone; twice as fast, one walking-street span over 5 cm: "
        "docs/speed.md)")
    occupied_threshold: float = 0.1
    score_sigma_cells: float = 1.0
    likelihood_sigma: float = Field(0.19, gt=0, description="m; per-beam likelihood exp(-d^2 / 2 sigma^2)")
    null_distance: float = Field(0.7, gt=0, description="an unmatched beam counts as this far off")
    min_matched_fraction: float = Field(0.3, ge=0, le=1, description="below: the match failed, sample odometry")
    chord_min_incidence_deg: float = Field(
        8.0, ge=0, le=90, description="the maps the filter and LiDAR odometry match against join two neighbouring "
        "beams' hits along their chord where it meets the beams at more than this angle (a surface, not an edge "
        "and what lies behind it); 90: hits alone")
    weak_information: float = Field(
        0.35, ge=0, description="beams: a scan that fixes a direction of motion less than this leaves it "
        "unconstrained (slam/information.py; a plain corridor with 3 cm range noise: ~0.1, a door frame in view: 0.5+)")

    def climb(self, halvings: int, finished_map: bool = False) -> tuple[int, int]:
        """(halvings, Gauss-Newton steps) of a scan match whose climb alone would halve its steps
        `halvings` times: a match in the filter or LiDAR odometry, or (finished_map) against a map
        that no longer changes."""
        steps = self.finished_map_gauss_newton if finished_map else self.gauss_newton
        if steps == 0:
            return halvings, 0
        return min(halvings, self.gauss_newton_after), steps


class LidarOdometryConfig(_Section):
    """[slam.lidar_odometry]: LiDAR odometry (slam/lidar_odometry.py), scan-to-local-map matching:
    the motion source without wheel odometry, and the check of the wheels with it."""

    local_map_scans: int = Field(60, gt=1, description="scans in a local map before it restarts")
    integrate_translation: float = 0.1
    integrate_rotation_deg: float = 2.0
    good_match_fraction: float = Field(0.6, description="below: search a window instead of hill climbing")
    search_window: float = 0.3
    search_window_deg: float = 10.0
    coarse_kernel: int = Field(3, ge=1, description="cells each side of the coarse matching window")
    search_gain: float = Field(1.2, description="a searched match replaces the hill climb's if this much better")
    restart_after: int = Field(5, ge=1, description="LiDAR odometry starts its local maps again after this "
                               "many poorly matched scans in a row")
    max_hit_range: float | None = Field(
        40.0, gt=0, description="m: LiDAR odometry's local maps keep the hits up to this range or the laser's, "
        "the lesser (free space up to map.max_free_range's); None: the laser's range. Further off, the local "
        "map's heading error, weighed by the range, outweighs what a hit fixes (the hospital's halls)")
    max_speed: float = Field(3.0, gt=0, description="m/s: the rig's top speed (walking, pushed, driven slowly)")
    max_turn_rate_deg: float = Field(180.0, gt=0, description="deg/s")
    min_incidence_deg: float = Field(8.0, ge=0, lt=90, description="LiDAR odometry leaves out beams "
                                     "meeting their surface at less than this angle (0: none)")
    weak_direction_ratio: float = Field(
        0.15, ge=0, le=1, description="LiDAR odometry adds the beams that hold a direction of motion the evenly "
        "spaced ones leave weaker than this fraction of the strongest (a wall's few posts); 0: never")
    weak_axis_from_prediction: bool = Field(
        True, description="LiDAR odometry as the motion source (no wheel odometry): along the direction a scan "
        "leaves unfixed (matching.weak_information), the match keeps the recent velocity (it slides back towards the "
        "local map's scans there)")
    velocity_window_s: float = Field(1.0, gt=0, description="... the velocity of the scans of this last while "
                                     "that fixed every direction")
    hold_min_scans: int = Field(5, ge=1, description="... where at least this many fit in that while: a "
                                "slower laser sees the rig change its speed between two scans (the hospital "
                                "log's 1.6 scans a second)")


class UncertaintyConfig(_Section):
    """[slam.uncertainty]: where the map is unsure (slam/uncertainty.py), the weak stretches stored
    with the trajectory."""

    failed_fraction: float = Field(0.5, ge=0, le=1, description="a filter update with at least this "
                                   "fraction of failed matches is a weak stretch")
    spread_m: float = Field(0.5, gt=0, description="m: particles spread wider than this have lost track (a "
                            "long corridor spreads them along it by the motion model's noise: MIT CSAIL's "
                            "median 0.15 m, its largest 0.41)")
    spread_window_m: float = Field(10.0, gt=0, description="m: ... the spread of the particles' motion over this "
                                   "much of the walk back: a spread that arose further back and that no scan can "
                                   "resolve (a corridor longer than the range) is no doubt about the map here")
    min_length_m: float = Field(1.0, ge=0, description="m: shorter unconstrained runs are not flagged (either "
                                "motion source bridges a metre without a door frame in view to a cm or two)")
    merge_gap_m: float = Field(1.0, ge=0, description="m: weak runs closer than this are one stretch")


class RefinementConfig(_Section):
    """[slam.refinement]: every scan matched against the finished map after the graph optimisation
    (slam/refine.py), and again after a review."""

    enabled: bool = Field(True, description="refine every scan's pose against the optimised map (else the graph's "
                          "correction alone moves them)")
    min_matched: float = Field(0.5, ge=0, le=1, description="below: the scan keeps its pose")
    max_shift: float = Field(0.15, gt=0, description="m: a refinement moving a scan further is refused")
    max_turn_deg: float = Field(3.0, gt=0)
    rerefine_min_shift: float = Field(0.002, ge=0, description="m: a re-optimisation (after a review) refines "
                                      "again only the scans its graph moved further than this, or turned more "
                                      "than rerefine_min_turn_deg; the others keep their refined poses, and a sub-map whose "
                                      "nodes all moved less keeps its rendering (0: every scan and sub-map)")
    rerefine_min_turn_deg: float = Field(0.05, ge=0)


class KeyframeConfig(_Section):
    """[slam.keyframes]: the keyframe nodes of the pose graph and the edges between consecutive ones
    (slam/keyframes.py)."""

    min_translation: float = Field(0.25, gt=0, description="new keyframe node after this many metres")
    min_rotation_deg: float = Field(10.0, gt=0, description="... or after this many degrees of turn")
    edge_source: Literal["auto", "filter", "motion", "mean"] = Field(
        "auto", description="the relative poses of the edges between consecutive nodes: the filter's, the motion "
        "source's (odometry or LiDAR odometry), or their mean where they agree; auto = the mean where LiDAR "
        "odometry is the motion source, else the filter's")
    edges_with_wheels: bool = Field(
        True, description="with wheel odometry as the motion source and the filter's own edges (edge_source auto "
        "or filter): an edge between consecutive nodes whose "
        "scans left an axis unfixed (weak_edge_sigma_per_m) is fused with the wheels' motion over it, weighed "
        "by the filter's motion model (filter.srr, srt, str, stt), if the wheels agree with the filter "
        "(wheels_max_disagreement)")
    wheels_max_disagreement: float = Field(
        0.25, ge=0, description="the wheels are fused into the edges only if they stray from the filter's "
        "motion by at most this share of the motion model's variance (keyframes.wheel_disagreement; 1: as "
        "much as the model allows)")
    jump_gate_sigma: float = Field(
        5.0, ge=0, description="with the wheels in the edges (wheels_max_disagreement): inside a stretch of "
        "jump_window edges where the filter moved sideways more than this many of the wheels' own sigmas away from "
        "them, the edges take the wheels' motion across the heading: the filter jumped back onto its map of an "
        "earlier pass, and the graph spreads that over the loop only without it (keyframes.sideways_jumps); 0: never")
    jump_window: int = Field(4, ge=1, description="... edges (about a metre)")
    edge_window_m: float = Field(5.0, gt=0, description="mean edges: the stretch over which the two must agree")
    edge_max_disagreement: float | None = Field(
        None, ge=0, description="mean edges: more disagreement than this fraction of the stretch's length, and "
        "the edge is the filter's; none (the default): the mean on every edge. Where the two part, neither is "
        "known to be right: LiDAR odometry's local map can slide, and the filter's best particle random-walks "
        "along a corridor its scans barely fix, or closes its own loop with a jump the graph should spread "
        "(docs/slam.md, \"The edges where the filter and LiDAR odometry part\")")
    # an edge's covariance: sigma = base + factor * |motion|, per axis
    odom_sigma_xy_base: float = 0.02
    odom_sigma_xy_per_m: float = 0.05
    odom_sigma_theta_base_deg: float = 0.5
    odom_sigma_theta_per_rad: float = 0.05
    weak_edge_sigma_per_m: float = Field(0.3, ge=0, description="an edge whose scans left an axis unfixed: its "
                                         "sigma along it per metre moved (LiDAR odometry can stall there)")


class SlamConfig(_Section):
    """The 2D SLAM: the motion source, and a section for each of its components."""

    method: Literal["rbpf", "odometry-passthrough"] = "rbpf"
    motion: Literal["auto", "odometry", "lidar"] = Field(
        "auto", description="the filter's motion source: auto = wheel odometry checked against LiDAR odometry "
        "if the recording has odometry (the better-matching of the two wherever they differ), else LiDAR "
        "odometry; odometry = wheel odometry alone; lidar = LiDAR odometry alone")
    filter: FilterConfig = FilterConfig()
    matching: MatchConfig = MatchConfig()
    lidar_odometry: LidarOdometryConfig = LidarOdometryConfig()
    keyframes: KeyframeConfig = KeyframeConfig()
    refinement: RefinementConfig = RefinementConfig()
    uncertainty: UncertaintyConfig = UncertaintyConfig()

    @model_validator(mode="before")
    @classmethod
    def _sections_of_flat_keys(cls, data: Any) -> Any:
        """A config written before the sections (flat [slam] keys, as stored with earlier jobs)
        reads as it did: each key goes to its component's section under its new name."""
        if not isinstance(data, dict) or not any(k in LEGACY_SLAM_KEYS for k in data):
            return data
        data = dict(data)
        for old in [k for k in data if k in LEGACY_SLAM_KEYS]:
            section, new = LEGACY_SLAM_KEYS[old]
            part = data.get(section)
            part = dict(part) if isinstance(part, dict) else part.model_dump() if isinstance(part, BaseModel) else {}
            if new in part:
                raise ValueError(f"{old} and {section}.{new} are the same setting: give it once")
            part[new] = data.pop(old)
            data[section] = part
        return data


class MapConfig(_Section):
    resolution: float = Field(0.05, gt=0, description="cell size in metres")
    grid_size: int = Field(65536, gt=0, description="N of the global N x N cell index space")
    tile_size: int = Field(64, gt=0, description="n of the n x n tiles")
    submap_length_m: float = Field(25.0, gt=0, description="trajectory length covered by one sub-map")
    max_free_range: float = Field(30.0, gt=0, description="free space is marked along a beam up to this range")
    occupied_threshold: float = Field(0.25, gt=0, le=1, description="p(occupied) from which a cell is a wall in map.pgm")


class LoopConfig(_Section):
    """Loop closure: where to look, how to verify, what to accept without review."""
    lidar: bool = Field(True, description="search LiDAR candidates (nodes close in the estimate, far apart in time)")
    visual: bool = Field(True, description="search visual candidates (when the recording has a camera)")
    vocabulary: str | None = Field(None, description="a vocabulary file (.npz); None: the one that ships")
    orb_features: int = Field(500, gt=0, description="ORB features per image")
    time_window_s: float = Field(30.0, gt=0, description="an image queries those taken this long before it (eq. 11)")
    min_normalised_score: float = Field(0.85, gt=0, description="L1 score / score against the previous image")
    island_gap: int = Field(3, ge=0, description="images: matches this close form one island")
    temporal_consistency: int = Field(8, ge=0, description="earlier queries whose islands must agree")
    min_gap_images: int = Field(5, ge=1, description="at most one visual candidate per this many images")
    lidar_window_scans: int = Field(11, ge=1, description="the LiDAR window L^s around an image time")
    visual_window_m: float = Field(2.0, gt=0, description="a visual match is searched this far around the earlier "
                                   "node's position, wherever the estimate has the later one")
    query_every_m: float = Field(1.0, gt=0, description="a LiDAR query every this many metres of trajectory")
    min_travel_m: float = Field(10.0, gt=0, description="trajectory between two nodes for them to be a loop")
    search_radius_m: float = Field(1.5, gt=0, description="nodes this close in the estimate are candidates ...")
    drift_per_m: float = Field(0.02, ge=0, description="... plus this much per metre travelled between them")
    max_search_radius_m: float = Field(5.0, gt=0)
    max_heading_diff_deg: float = Field(90.0, gt=0, description="views turned further apart share too little")
    window_m: float = Field(0.5, gt=0, description="matching window (either side), growing with drift_per_m")
    max_window_m: float = Field(2.0, gt=0)
    window_deg: float = Field(5.0, gt=0)
    drift_deg_per_m: float = Field(0.05, ge=0)
    max_window_deg: float = Field(20.0, gt=0)
    local_map_m: float = Field(8.0, gt=0, description="the earlier pass's local map: nodes this far along the trajectory")
    local_map_step_m: float = Field(0.5, gt=0, description="... one node per this much trajectory")
    candidate_min_matched: float = Field(0.4, ge=0, le=1, description="below this matched fraction: no candidate")
    icp_max_distance: float = Field(0.2, gt=0)
    icp_iterations: int = Field(30, gt=0)
    icp_voxel: float = Field(0.03, gt=0)
    icp_max_jump: float = Field(0.1, gt=0, description="m: ICP moving further than this from the match is not kept")
    icp_max_jump_deg: float = Field(2.0, gt=0)
    sigma_floor_xy: float = Field(0.02, gt=0, description="m: the least uncertainty a loop edge claims")
    sigma_floor_deg: float = Field(0.5, gt=0)
    # auto-acceptance: all must hold, else the candidate waits for review
    accept_matched: float = Field(0.75, ge=0, le=1)
    accept_icp_fitness: float = Field(0.8, ge=0, le=1)
    accept_icp_rmse: float = Field(0.05, gt=0)
    accept_max_sigma: float = Field(0.05, gt=0, description="m: the match's largest positional sigma")
    accept_min_constraint: float = Field(0.1, ge=0, le=1, description="the scan's walls: smallest / largest "
                                         "eigenvalue of sum(n n^T) of their normals (a corridor: near 0)")
    accept_max_drift_per_m: float = Field(
        0.05, ge=0, description="a loop that moves its later node further from where the map has it than this "
        "fraction of the trajectory walked between the two (plus accept_max_drift_floor_m) goes to review: no "
        "working map drifts that much (Intel at most 0.0095, FR079 0.006), a match at another place that looks "
        "the same does")
    accept_max_drift_floor_m: float = Field(0.5, ge=0)
    consistency: bool = Field(True, description="hold an automatically accepted loop that disagrees with the "
                              "others (loops/consistency.py)")
    consistency_floor_m: float = Field(0.25, gt=0, description="two loops disagree when the cycle through them and "
                                       "the estimate misses by more than this plus accept_max_drift_per_m x the "
                                       "estimate's trajectory in the cycle")


class GraphConfig(_Section):
    robust_kernel: Literal["cauchy", "huber", "none"] = Field("cauchy", description="on loop edges")
    robust_scale: float = Field(1.0, gt=0, description="the kernel's width in units of the edge's sigma")
    graduated_from: float = Field(30.0, ge=1, description="start the kernel this many times wider, narrowing by "
                                  "thirds (graduated non-convexity): right loops with large corrections survive")
    click_sigma: float = Field(0.05, gt=0, description="m: a landmark click in a sub-map")
    control_sigma: float = Field(0.005, gt=0, description="m: a control point's surveyed position")
    max_iterations: int = Field(100, gt=0)
    relative_tolerance: float = Field(1e-6, gt=0, description="the first optimisation stops when an iteration "
                                      "lowers the error by less than this fraction")
    reoptimise_tolerance: float = Field(1e-5, gt=0, description="... a re-optimisation, which starts at the last "
                                        "optimum (GTSAM's default)")


class CloudConfig(_Section):
    enabled: bool = Field(True, description="build the 3D cloud (when the recording has a vertical LiDAR)")
    max_range: float = Field(15.0, gt=0, description="m: beams beyond are left out (sparse, and far from any camera)")
    colour: bool = Field(True, description="colour from the camera images (when the recording has them)")
    colour_window_s: float = Field(0.5, gt=0, description="an image colours the points scanned this close in time")
    occlusion_window_s: float = Field(1.5, gt=0, description="... its depth buffer holds the points this close")
    depth_cell_deg: float = Field(1.5, gt=0, description="the depth buffer's cell, in degrees of view")
    occlusion_tolerance_m: float = Field(0.10, ge=0, description="a point this far behind the nearest in its cell "
                                         "is still seen ...")
    occlusion_tolerance_rel: float = Field(0.05, ge=0, description="... or this fraction of its depth")
    voxel_size: float = Field(0.0, ge=0, description="m: one point per voxel (mean position and colour); 0: all points")
    outlier_neighbours: int = Field(0, ge=0, description="statistical outlier removal over this many neighbours; 0: off")
    outlier_std_ratio: float = Field(2.0, gt=0)


class PipelineConfig(_Section):
    slam: SlamConfig = SlamConfig()
    map: MapConfig = MapConfig()
    loops: LoopConfig = LoopConfig()
    graph: GraphConfig = GraphConfig()
    cloud: CloudConfig = CloudConfig()


def _read_table(path: Path) -> dict:
    """A JSON or TOML file's top-level table; an InputError naming the file and line if it is not one."""
    try:
        text = path.read_text()
    except OSError as e:
        raise InputError(path, f"cannot be read: {e.strerror}") from None
    try:
        data = tomllib.loads(text) if path.suffix == ".toml" else json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"is not valid JSON: {e.msg}", line=e.lineno) from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, f"is not valid TOML: {e}") from None
    if not isinstance(data, dict):
        raise InputError(path, "must hold a table (a JSON object) at its top")
    return data


def _validate(model: type[BaseModel], data: dict, path: Path, table: tuple[str, ...] = ()):
    try:
        return model.model_validate(data)
    except ValidationError as e:
        err = e.errors()[0]
        raise InputError(path, err["msg"], field=".".join(str(x) for x in (*table, *err["loc"]))) from None


def load_config(path: str | Path | None) -> PipelineConfig:
    """Read a JSON or TOML config file; missing keys take their defaults."""
    if path is None:
        return PipelineConfig()
    path = Path(path)
    return _validate(PipelineConfig, _read_table(path), path)


class WorkerConfig(_Section):
    """A cluster worker's machine settings (`slamdesk worker --cluster --config FILE`, its
    [worker] table). Each is the environment variable named beside it, which a set variable
    overrides: the file is what a deployment writes once per machine."""

    name: str | None = Field(None, max_length=200, description="the worker's name in the jobs' records")
    data: Path | None = Field(None, description="this machine's data folder (SLAMDESK_DATA)")
    database_url: str | None = Field(None, description="the cluster's PostgreSQL (SLAMDESK_DATABASE_URL); keep "
                                     "its password in ~/.pgpass or PGPASSWORD rather than here")
    objects: str | None = Field(None, description="the object store, an fsspec URL (SLAMDESK_OBJECTS)")
    stale_s: float | None = Field(None, gt=0, description="a worker not heard from for this long is dead "
                                  "(SLAMDESK_STALE_S)")

    def environment(self) -> dict[str, str]:
        values = {"SLAMDESK_DATA": self.data, "SLAMDESK_DATABASE_URL": self.database_url,
                  "SLAMDESK_OBJECTS": self.objects, "SLAMDESK_STALE_S": self.stale_s}
        return {k: str(v) for k, v in values.items() if v is not None}


def load_worker_config(path: str | Path) -> WorkerConfig:
    path = Path(path)
    data = _read_table(path)
    other = sorted(set(data) - {"worker"})
    if other:
        raise InputError(path, f"has {other[0]!r}; a worker's file holds one [worker] table", field=other[0])
    return _validate(WorkerConfig, data.get("worker", {}), path, ("worker",))
