"""Collision queries through Drake SceneGraph, with every colliding pair named and classified."""

import dataclasses as dc

import numpy as np
from pydrake.geometry import QueryObject

from drake_mm.station import Station

# Category of a colliding pair of geometry groups (order-free).
_CATEGORY = {
    frozenset(["base", "table"]): "base-table",
    frozenset(["arm", "table"]): "arm-table",
    frozenset(["arm", "base"]): "arm-base",
    frozenset(["arm"]): "arm-self",
    frozenset(["arm", "object"]): "arm-object",
    frozenset(["base", "object"]): "base-object",
    frozenset(["object", "table"]): "object-table",
}
CATEGORIES = tuple(sorted(set(_CATEGORY.values())))


@dc.dataclass(frozen=True)
class Contact:
    """One colliding pair: its category and the two bodies ("model::body")."""

    category: str
    body_a: str
    body_b: str

    def __str__(self) -> str:
        return f"{self.category} ({self.body_a} vs {self.body_b})"


def classify_contacts(station: Station, query: QueryObject) -> list[Contact]:
    """Every penetrating pair of a SceneGraph query of ``station``'s scene, classified
    (sorted, each pair once): the categories of the stepped scene and of the simulator."""
    out = []
    for pair in query.ComputePointPairPenetration():
        ga, gb = station.geometry_group[pair.id_A], station.geometry_group[pair.id_B]
        ba, bb = station.geometry_body[pair.id_A], station.geometry_body[pair.id_B]
        if ba > bb:
            ba, bb = bb, ba
        out.append(Contact(_CATEGORY[frozenset([ga, gb])], ba, bb))
    return sorted(set(out), key=lambda c: (c.category, c.body_a, c.body_b))


class CollisionChecker:
    """Owns a diagram context of a :class:`Station` and answers collision queries on it.

    Args:
        station: The station to query; its collision filters apply.
    """

    def __init__(self, station: Station):
        self.station = station
        self.context = station.diagram.CreateDefaultContext()
        self.plant_context = station.plant.GetMyMutableContextFromRoot(self.context)
        self._query_port = station.plant.get_geometry_query_input_port()
        self._arm = station.plant.GetModelInstanceByName("ur5e")

    def set_positions(self, q: np.ndarray) -> None:
        """Sets all generalized positions, shape (n_q,)."""
        self.station.plant.SetPositions(self.plant_context, q)

    def set_arm(self, q_arm: np.ndarray) -> None:
        """Sets only the six arm joints (rad)."""
        self.station.plant.SetPositions(self.plant_context, self._arm, q_arm)

    def query(self) -> QueryObject:
        return self._query_port.Eval(self.plant_context)

    def in_collision(self) -> bool:
        """True if any unfiltered pair penetrates at the current positions."""
        return self.query().HasCollisions()

    def contacts(self) -> list[Contact]:
        """Every penetrating pair at the current positions, classified."""
        return classify_contacts(self.station, self.query())

    def clearance(self, group: str, others: tuple[str, ...], max_distance: float) -> float:
        """Smallest signed distance (m) between a geometry of ``group`` (of
        ``Station.geometry_group``) and one of ``others``, over unfiltered pairs, capped at
        ``max_distance`` (pairs farther apart are not computed)."""
        groups, best = self.station.geometry_group, max_distance
        for pair in self.query().ComputeSignedDistancePairwiseClosestPoints(max_distance):
            a, b = groups[pair.id_A], groups[pair.id_B]
            if (a == group and b in others) or (b == group and a in others):
                best = min(best, pair.distance)
        return best

    def minimum_distance(self, max_distance: float = 1.0) -> float:
        """Smallest signed distance over all unfiltered pairs (m), capped at ``max_distance``."""
        pairs = self.query().ComputeSignedDistancePairwiseClosestPoints(max_distance)
        return min([p.distance for p in pairs], default=max_distance)
