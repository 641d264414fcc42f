"""The simulated world (PyBullet): two Panda arms, the tasks' objects, IK, motion planning."""

#: how a grasp holds its object once friction has verified it (gfc.sim.world.World.hold): the
#: pads' friction alone, or a fixed constraint of bounded force until the fingers open
HOLDS = ("friction", "firm")
