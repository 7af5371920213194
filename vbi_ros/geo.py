"""Chainage along a straight route <-> WGS-84 latitude/longitude (local flat-earth approximation)."""
from __future__ import annotations

import numpy as np

EARTH_RADIUS_M = 6378137.0


def chainage_to_latlon(chainage_m, origin_lat_deg: float, origin_lon_deg: float,
                       heading_deg: float = 90.0):
    """Map chainage (m along the road from the origin) to (lat, lon) in degrees.

    Heading is clockwise from north (90 = east). For heading east this is the brief's
    ``lon = lon0 + c / (R cos lat0) * 180/pi``.
    """
    c = np.asarray(chainage_m, dtype=float)
    h = np.deg2rad(heading_deg)
    north_m = c * np.cos(h)
    east_m = c * np.sin(h)
    lat = origin_lat_deg + np.rad2deg(north_m / EARTH_RADIUS_M)
    lon = origin_lon_deg + np.rad2deg(east_m / (EARTH_RADIUS_M * np.cos(np.deg2rad(origin_lat_deg))))
    return lat, lon


def latlon_to_local_m(lat_deg, lon_deg, origin_lat_deg: float, origin_lon_deg: float):
    """(east_m, north_m) of points relative to an origin (equirectangular, fine over kilometres)."""
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    north_m = np.deg2rad(lat - origin_lat_deg) * EARTH_RADIUS_M
    east_m = np.deg2rad(lon - origin_lon_deg) * EARTH_RADIUS_M * np.cos(np.deg2rad(origin_lat_deg))
    return east_m, north_m


def distance_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg):
    """Approximate ground distance between two points (equirectangular; metres)."""
    east, north = latlon_to_local_m(lat2_deg, lon2_deg, lat1_deg, lon1_deg)
    return np.hypot(east, north)
