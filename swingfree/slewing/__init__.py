"""The slewing machine in 3-D (issue 20): four tyres, a slew joint, a spherical-pendulum payload.

``swingfree.slewing.model.SlewingExcavator`` is the model; ``slewing.params`` its data,
``slewing.kinematics`` its coordinates and frames, ``slewing.dynamics`` the Lagrangian,
``slewing.stability`` u_s over the support polygon. See docs/slewing.md.
"""
