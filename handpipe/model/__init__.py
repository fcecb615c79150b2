"""The hand model: the kinematic tree, its DH templates and imports, tendons, statics.

Everything here is pure model: no stage, no file output. ``resolve`` turns a
hand config into a :class:`~handpipe.model.resolve.HandSpec`; ``tree`` is the
general kinematic tree every hand becomes; ``kinematics`` wraps Pinocchio;
``tendons`` and ``statics`` are tendon kinematics and quasi-static equilibrium.
"""
