"""Hand-authored scenes with known geometry: for tests (every package's) and as small examples
of the scene format."""

from scanbot_sim_bridge.core.scene import Door, Pose2D, Room, Scene, SceneObject

H = 2.5


def box_room(with_object: bool = True) -> Scene:
    """One 4 × 3 m room (interior x 0..4, y 0..3), 0.2 m walls, an optional 1 m cube at (2, 1.5).

    Visible areas: floor 12 − 1 = 11 m², interior walls 14 × 2.5 = 35 m², cube 5 faces = 5 m².
    """
    t = 0.2
    walls = (
        (-t, -t, 0.0, 4 + t, 0.0, H),
        (-t, 3.0, 0.0, 4 + t, 3 + t, H),
        (-t, 0.0, 0.0, 0.0, 3.0, H),
        (4.0, 0.0, 0.0, 4 + t, 3.0, H),
    )
    objs = (
        (SceneObject(7, "cabinet", 1, ((1.5, 1.0, 0.0, 2.5, 2.0, 1.0),)),) if with_object else ()
    )
    return Scene(
        wall_height_m=H,
        bounds_m=(-t, -t, 4 + t, 3 + t),
        rooms=(Room(1, "living", (0.0, 0.0, 4.0, 3.0)),),
        doors=(),
        walls_m=walls,
        objects=objs,
        start=Pose2D(0.6, 0.6, 0.0),
    )


def two_rooms() -> Scene:
    """Two 3 × 3 m rooms joined by a 1 m door in a 0.1 m wall at x = 3.05."""
    t, w = 0.2, 0.1
    walls = (
        (-t, -t, 0.0, 6.1 + t, 0.0, H),
        (-t, 3.0, 0.0, 6.1 + t, 3 + t, H),
        (-t, 0.0, 0.0, 0.0, 3.0, H),
        (6.1, 0.0, 0.0, 6.1 + t, 3.0, H),
        (3.0, 0.0, 0.0, 3.0 + w, 1.0, H),
        (3.0, 2.0, 0.0, 3.0 + w, 3.0, H),
        (3.0, 1.0, 2.0, 3.0 + w, 2.0, H),
    )
    return Scene(
        wall_height_m=H,
        bounds_m=(-t, -t, 6.1 + t, 3 + t),
        rooms=(Room(1, "living", (0.0, 0.0, 3.0, 3.0)), Room(2, "bedroom", (3.1, 0.0, 6.1, 3.0))),
        doors=(Door((3.0, 1.0, 3.1, 2.0), 2.0, (1, 2)),),
        walls_m=walls,
        objects=(SceneObject(1, "bed", 2, ((4.5, 0.5, 0.0, 5.5, 2.5, 0.5),)),),
        start=Pose2D(1.5, 1.5, 0.0),
    )
