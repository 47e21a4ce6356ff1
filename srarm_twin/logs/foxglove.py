"""Foxglove schemas and messages for the arm, so a run's log opens in Foxglove's 3D panel.

  geom = ArmGeometry.from_params(params)
  scene = arm_scene(t_ns, geom, truth=True)                   # a foxglove.SceneUpdate (dict)
  tf = frame_transform(t_ns, "world", "link", geom.hinge, quaternion_about_y(q))

Frames: "world" (z up, the MJCF world), "link" (rotated about the hinge axis +y by the
measured angle, origin on the hinge), "link_true" (twin runs: the simulated angle). q = 0
hangs down (-z); positive q turns about +y, as in models/srarm.xml. Entities have lifetime 0
and frame_locked true. Schemas follow foxglove-sdk's FrameTransform.json and SceneUpdate.json
(unused primitive arrays sent empty); timestamps are {"sec", "nsec"}."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from srarm_twin.core.params import LinkParams, SensorParams

#: The hinge (base body) position in the world, m: models/srarm.xml, <body name="base" pos="0 0 0.55">.
HINGE = (0.0, 0.0, 0.55)

FRAME_TRANSFORM = "foxglove.FrameTransform"
SCENE_UPDATE = "foxglove.SceneUpdate"


# --------------------------------------------------------------------------- schema pieces
def time_schema(description: str, *, duration: bool = False) -> dict[str, Any]:
    sec: dict[str, Any] = {"type": "integer"} if duration else {"type": "integer", "minimum": 0}
    return {"type": "object", "title": "duration" if duration else "time",
            "properties": {"sec": sec, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
            "description": description}


def _numbers(title: str, description: str, names: str, what: Mapping[str, str]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object",
            "properties": {k: {"type": "number", "description": what[k]} for k in names},
            "required": list(names)}


def _vector3(description: str) -> dict[str, Any]:
    return _numbers("foxglove.Vector3", description, "xyz", {k: f"{k} coordinate length" for k in "xyz"})


def _quaternion(description: str) -> dict[str, Any]:
    return _numbers("foxglove.Quaternion", description, "xyzw", {k: f"{k} value" for k in "xyzw"})


def _color(description: str) -> dict[str, Any]:
    names = {"r": "Red", "g": "Green", "b": "Blue", "a": "Alpha"}
    return _numbers("foxglove.Color", description, "rgba", {k: f"{v} value between 0 and 1" for k, v in names.items()})


def _pose(description: str) -> dict[str, Any]:
    return {"title": "foxglove.Pose", "description": description, "type": "object",
            "properties": {"position": _vector3("Point denoting position in 3D space"),
                           "orientation": _quaternion("Quaternion denoting orientation in 3D space")},
            "required": ["position", "orientation"]}


def _primitive(title: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": {"title": title, "description": description, "type": "object",
                                       "properties": props, "required": list(props)}}


def frame_transform_schema() -> dict[str, Any]:
    """foxglove.FrameTransform as JSON Schema."""
    return {
        "title": FRAME_TRANSFORM,
        "description": "A transform between two reference frames in 3D space",
        "type": "object",
        "properties": {
            "timestamp": time_schema("Timestamp of transform"),
            "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
            "child_frame_id": {"type": "string", "description": "Name of the child frame"},
            "translation": _vector3("Translation component of the transform"),
            "rotation": _quaternion("Rotation component of the transform"),
        },
        "required": ["timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation"],
    }


def scene_update_schema() -> dict[str, Any]:
    """foxglove.SceneUpdate as JSON Schema (cubes, cylinders and spheres spelled out)."""
    def loose(title: str) -> dict[str, Any]:
        return {"type": "array", "items": {"title": title, "type": "object"}}

    entity = {
        "title": "foxglove.SceneEntity",
        "description": "A visual element in a 3D scene. An entity may be composed of multiple primitives "
                       "which all share the same frame of reference.",
        "type": "object",
        "properties": {
            "timestamp": time_schema("Timestamp of the entity"),
            "frame_id": {"type": "string", "description": "Frame of reference"},
            "id": {"type": "string", "description": "Identifier for the entity"},
            "lifetime": time_schema("Length of time (relative to `timestamp`) after which the entity should be "
                              "automatically removed. Zero value indicates the entity should remain visible "
                              "until it is replaced or deleted.", duration=True),
            "frame_locked": {"type": "boolean", "description": "Whether the entity should follow the frame "
                                                               "specified in `frame_id` (true)"},
            "metadata": {"type": "array", "items": {
                "title": "foxglove.KeyValuePair", "type": "object",
                "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
                "required": ["key", "value"]}},
            "arrows": loose("foxglove.ArrowPrimitive"),
            "cubes": _primitive("foxglove.CubePrimitive", "A primitive representing a cube or rectangular prism", {
                "pose": _pose("Position of the center of the cube and orientation of the cube"),
                "size": _vector3("Size of the cube along each axis"),
                "color": _color("Color of the cube")}),
            "spheres": _primitive("foxglove.SpherePrimitive", "A primitive representing a sphere or ellipsoid", {
                "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
                "size": _vector3("Size (diameter) of the sphere along each axis"),
                "color": _color("Color of the sphere")}),
            "cylinders": _primitive("foxglove.CylinderPrimitive", "A primitive representing a cylinder, "
                                    "elliptic cylinder, or truncated cone", {
                "pose": _pose("Position of the center of the cylinder and orientation of the cylinder. "
                              "The flat face(s) are perpendicular to the z-axis."),
                "size": _vector3("Size of the cylinder's bounding box"),
                "bottom_scale": {"type": "number", "description": "0-1, ratio of the diameter of the "
                                 "cylinder's bottom face (min z) to the bottom of the bounding box"},
                "top_scale": {"type": "number", "description": "0-1, ratio of the diameter of the "
                              "cylinder's top face (max z) to the top of the bounding box"},
                "color": _color("Color of the cylinder")}),
            "lines": loose("foxglove.LinePrimitive"),
            "triangles": loose("foxglove.TriangleListPrimitive"),
            "texts": loose("foxglove.TextPrimitive"),
            "models": loose("foxglove.ModelPrimitive"),
        },
        "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes",
                     "spheres", "cylinders", "lines", "triangles", "texts", "models"],
    }
    deletion = {
        "title": "foxglove.SceneEntityDeletion", "type": "object",
        "properties": {"timestamp": time_schema("Timestamp of the deletion"),
                       "type": {"title": "foxglove.SceneEntityDeletionType",
                                "oneOf": [{"title": "MATCHING_ID", "const": 0}, {"title": "ALL", "const": 1}]},
                       "id": {"type": "string"}},
        "required": ["timestamp", "type", "id"],
    }
    return {
        "title": SCENE_UPDATE,
        "description": "An update to the entities displayed in a 3D scene",
        "type": "object",
        "properties": {"deletions": {"type": "array", "items": deletion, "description": "Scene entities to delete"},
                       "entities": {"type": "array", "items": entity,
                                    "description": "Scene entities to add or replace"}},
        "required": ["deletions", "entities"],
    }


# --------------------------------------------------------------------------- messages
def stamp(t_ns: int) -> dict[str, int]:
    """{"sec", "nsec"} of a nonnegative time in integer nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    if sec < 0:
        raise ValueError(f"Foxglove times must be >= 0 ns, got {t_ns}")
    return {"sec": sec, "nsec": nsec}


def quaternion_about_y(q: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by q rad about +y."""
    return (0.0, math.sin(q / 2.0), 0.0, math.cos(q / 2.0))


def _keyed(names: str, values: Sequence[float]) -> dict[str, float]:
    """{"x": v[0], "y": v[1], ...} for names "xyz", floats."""
    return dict(zip(names, map(float, values)))


def frame_transform(t_ns: int, parent: str, child: str, translation: Sequence[float],
                    rotation: Sequence[float]) -> dict[str, Any]:
    """A foxglove.FrameTransform: child's pose in parent (translation m, rotation quaternion x, y, z, w)."""
    return {"timestamp": stamp(t_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _keyed("xyz", translation), "rotation": _keyed("xyzw", rotation)}


def frame_transform_template(parent: str, child: str, translation: Sequence[float]) -> bytes:
    """frame_transform()'s JSON about +y as a fixed-width template: sec, nsec, rotation.y, rotation.w."""
    for name in (parent, child):
        if any(c in name for c in '"\\%'):
            raise ValueError(f"frame name {name!r} must not contain quotes, backslashes or %")
    x, y, z = (repr(float(v)) for v in translation)
    return (b'{"timestamp":{"sec":%-10d,"nsec":%-9d},"parent_frame_id":"' + parent.encode()
            + b'","child_frame_id":"' + child.encode() + b'","translation":{"x":' + x.encode()
            + b',"y":' + y.encode() + b',"z":' + z.encode()
            + b'},"rotation":{"x":0.0,"y":%-24.17g,"z":0.0,"w":%-24.17g}}')


def primitive(position: Sequence[float], size: Sequence[float], rgba: Sequence[float],
              orientation: Sequence[float] = (0.0, 0.0, 0.0, 1.0), **scales: float) -> dict[str, Any]:
    """A cube, sphere or cylinder: centre m, size m (along the axes it is turned to), colour,
    orientation quaternion x, y, z, w; a cylinder's bottom_scale, top_scale."""
    return {"pose": {"position": _keyed("xyz", position), "orientation": _keyed("xyzw", orientation)},
            "size": _keyed("xyz", size), **scales, "color": _keyed("rgba", rgba)}


def cylinder_along_y(position: Sequence[float], diameter: float, length: float,
                     rgba: Sequence[float]) -> dict[str, Any]:
    """A cylinder whose axis is +y (Foxglove cylinders stand along z: turned -90° about x)."""
    h = math.sqrt(0.5)
    return primitive(position, (diameter, diameter, length), rgba, (-h, 0.0, 0.0, h), bottom_scale=1.0,
                     top_scale=1.0)


def scene_entity(t_ns: int, frame_id: str, entity_id: str, *, cubes: Sequence[Mapping] = (),
                 cylinders: Sequence[Mapping] = (), spheres: Sequence[Mapping] = ()) -> dict[str, Any]:
    """A foxglove.SceneEntity that stays until replaced (lifetime 0) and follows its frame."""
    return {"timestamp": stamp(t_ns), "frame_id": frame_id, "id": entity_id,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": [],
            "arrows": [], "cubes": list(cubes), "spheres": list(spheres), "cylinders": list(cylinders),
            "lines": [], "triangles": [], "texts": [], "models": []}


@dataclass(frozen=True)
class ArmGeometry:
    """What Foxglove needs to draw the arm, m; and the sensor scale.

    hinge: world position. length, width, thickness: the bar (along -z, y, x of the link frame).
    tip_mass, tip_radius: a sphere drawn when tip_mass > 0. volts_per_rad, offset: angle =
    (volts - offset) / volts_per_rad. The values are TwinParams' (checked there; defaults its own)."""

    hinge: tuple[float, float, float] = HINGE
    length: float = LinkParams.length
    width: float = LinkParams.width
    thickness: float = LinkParams.thickness
    tip_mass: float = LinkParams.tip_mass
    tip_radius: float = LinkParams.tip_radius
    volts_per_rad: float = SensorParams.volts_per_rad
    offset: float = SensorParams.offset

    @classmethod
    def from_params(cls, params: Any | None) -> ArmGeometry:
        """From a TwinParams (None: the defaults)."""
        if params is None:
            return cls()
        link, sensor = params.link, params.sensor
        return cls(HINGE, link.length, link.width, link.thickness, link.tip_mass, link.tip_radius,
                   sensor.volts_per_rad, sensor.offset)

    def angle(self, volts: Any) -> Any:
        """Measured link angle, rad, from potentiometer volts (scalar or array)."""
        return (volts - self.offset) / self.volts_per_rad


LINK_RGBA = (0.85, 0.45, 0.10, 1.0)
TRUE_RGBA = (0.20, 0.55, 0.95, 0.35)
HOUSING_RGBA = (0.25, 0.27, 0.30, 1.0)


def _link_primitives(geom: ArmGeometry, rgba: Sequence[float]) -> dict[str, list]:
    bar = primitive((0.0, 0.0, -geom.length / 2), (geom.thickness, geom.width, geom.length), rgba)
    hub = cylinder_along_y((0.0, 0.0, 0.0), 0.036, 0.016, rgba)
    spheres = [primitive((0.0, 0.0, -geom.length), (2 * geom.tip_radius,) * 3, rgba)] if geom.tip_mass > 0 else []
    return {"cubes": [bar], "cylinders": [hub], "spheres": spheres}


def arm_scene(t_ns: int, geom: ArmGeometry, *, truth: bool = False) -> dict[str, Any]:
    """A foxglove.SceneUpdate: the base in "world", the link in "link" (translucent in "link_true")."""
    hx, hy, hz = geom.hinge
    stand = max(hz - 0.035, 0.01)  # a post from the floor (z = 0) up to the motor housing
    base = scene_entity(t_ns, "world", "base",
                        cylinders=[cylinder_along_y((hx, hy + 0.06, hz), 0.07, 0.08, HOUSING_RGBA),
                                   cylinder_along_y((hx, hy + 0.02, hz), 0.012, 0.06, HOUSING_RGBA)],
                        cubes=[primitive((hx, hy + 0.06, stand / 2), (0.05, 0.05, stand), HOUSING_RGBA)])
    entities = [base, scene_entity(t_ns, "link", "link", **_link_primitives(geom, LINK_RGBA))]
    if truth:
        entities.append(scene_entity(t_ns, "link_true", "link_true", **_link_primitives(geom, TRUE_RGBA)))
    return {"deletions": [], "entities": entities}
