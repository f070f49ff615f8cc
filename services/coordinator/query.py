"""`swarm status` and `swarm export`: ask the running coordinator (its queryables) and format the answer."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from shared.bus import Bus, BusError, ZenohOptions
from shared.messages import MapSnapshot, MissionState

EARTH_RADIUS_M = 6_371_000.0


def _ask(options: ZenohOptions, timeout_s: float) -> tuple[MissionState, MapSnapshot]:
    with Bus(options, name="status") as bus:
        try:
            state = bus.get_one(bus.keys.mission_state, MissionState, timeout_s=timeout_s)
            snap = bus.get_one(bus.keys.map_snapshot, MapSnapshot, timeout_s=timeout_s)
        except BusError as e:
            raise RuntimeError(f"no coordinator answered on fleet {options.fleet!r}: {e}") from None
    return state, snap


def run_status(options: ZenohOptions, *, timeout_s: float = 3.0) -> dict:
    """Robots, tasks, coverage and candidate mines, as one JSON-able document."""
    state, snap = _ask(options, timeout_s)
    return {
        "scenario": state.scenario,
        "mission": state.kind,
        "done": state.done,
        "stamp_s": state.stamp_s,
        "robots": list(state.robots),
        "tasks_open": state.tasks_open,
        "coverage": round(state.coverage, 4),
        "detections": state.detections,
        "goals_reached": state.goals_reached,
        "mines": [
            {"id": m.mine_id, "x": m.x, "y": m.y, "probability": round(m.probability, 4), "status": m.status,
             "hits": m.hits}
            for m in snap.mines
        ],
        "obstacles": [{"x": o.x, "y": o.y, "radius_m": o.radius_m} for o in snap.obstacles],
    }


def _to_geo(x: float, y: float, geo_origin: tuple[float, float] | None) -> list[float]:
    """Scenario metres -> [lon, lat] (local equirectangular about the origin), or [x, y] without an origin."""
    if geo_origin is None:
        return [round(x, 4), round(y, 4)]
    lat0, lon0 = geo_origin
    lat = lat0 + math.degrees(y / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(x / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return [round(lon, 8), round(lat, 8)]


def swept_polygons(snap: MapSnapshot) -> list[list[list[float]]]:
    """The swept cells as rectangles, one per run of swept cells in a row (x, y metres, closed rings)."""
    grid = np.frombuffer(snap.coverage_grid, dtype=np.uint8).reshape(snap.rows, snap.cols) > 0
    x0, y0 = snap.origin
    c = snap.cell_m
    rings = []
    for i in range(snap.rows):
        row = np.concatenate([[False], grid[i], [False]])
        edges = np.flatnonzero(np.diff(row.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            xa, xb, ya, yb = x0 + a * c, x0 + b * c, y0 + i * c, y0 + (i + 1) * c
            rings.append([[xa, ya], [xb, ya], [xb, yb], [xa, yb], [xa, ya]])
    return rings


def geojson(state: MissionState, snap: MapSnapshot, geo_origin: tuple[float, float] | None = None) -> dict:
    """Mines (probability, status), obstacles (polygons) and the swept area (a MultiPolygon)."""

    def pt(x, y):
        return _to_geo(x, y, geo_origin)

    features = []
    for m in snap.mines:
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": pt(m.x, m.y)},
                         "properties": {"kind": "mine", "id": m.mine_id, "probability": m.probability,
                                        "status": m.status, "hits": m.hits}})
    for o in snap.obstacles:
        ring = [pt(o.x + o.radius_m * math.cos(t), o.y + o.radius_m * math.sin(t))
                for t in np.linspace(0, 2 * math.pi, 25)]
        features.append({"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring]},
                         "properties": {"kind": "obstacle", "radius_m": o.radius_m}})
    swept = [[[pt(x, y) for x, y in ring]] for ring in swept_polygons(snap)]
    features.append({"type": "Feature", "geometry": {"type": "MultiPolygon", "coordinates": swept},
                     "properties": {"kind": "swept", "coverage": state.coverage}})
    doc = {"type": "FeatureCollection", "features": features,
           "properties": {"scenario": state.scenario, "mission": state.kind, "stamp_s": state.stamp_s,
                          "coordinates": "lon/lat (WGS84)" if geo_origin else "scenario metres"}}
    return doc


def run_export(options: ZenohOptions, path: str | Path, *, timeout_s: float = 3.0,
               geo_origin: tuple[float, float] | None = None) -> dict:
    state, snap = _ask(options, timeout_s)
    doc = geojson(state, snap, geo_origin)
    Path(path).write_text(json.dumps(doc))
    return doc
