"""Robot learning of cutting skills: DMPs on SO(3), non-holonomic DMPs, medium classification,
the sawing-parameter excision generator, a simulated phantom and Bayesian optimisation.

Thesis chapters 2.4.2, 3, 4 and 6. Pure array code on numpy, scipy and scikit-learn only.

Notation (shapes in brackets; SI units, angles in radians)
-----------------------------------------------------------
``t`` (n,)              sample times, s
``x`` (n,)              phase of the canonical system (2.16), from 1 decaying at rate ``alpha_s``
``tau``                 temporal scaling; the demonstrated duration unless given
``alpha, beta``         spring-damper gains (alpha_z, beta_z in 2.14; alpha_x, beta_x in 4.19)
``Psi_i, c_i, h_i``     Gaussian basis, centres and widths of the forcing term (2.15)
``w`` (N, d)            forcing weights, fitted by ridge regression
``y, p`` (n, d), (n, 3) position trajectory; ``p_dot`` its velocity, m/s
``R`` (n, 3, 3)         orientation of the blade frame in the world frame (rotation matrix)
``w`` (n, 3)            world-frame angular velocity, ``R_dot = [w] R`` (4.1)
``exp, log``            maps between rotation vectors and SO(3) (4.2-4.4), :mod:`.so3`
``x_b, y_b, z_b``       blade axes; ``c = R y_b`` the lateral axis (4.16)
``f_con`` (3,)          Udwadia-Kalaba constraint force (4.15, 4.18)
``Pr(m, t)``            classifier probability of the stiff medium at step ``t`` (3.1)
``K_t`` (d,)            correction gain of (3.1, 3.2)

Quaternions appear only at the edges, always scalar-last ``(x, y, z, w)`` as scipy uses them.

Modules
-------
:mod:`.dmp`             discrete DMP (2.14-2.16) and its pure functions
:mod:`.so3`             exp/log maps, quaternion and Euler conversions
:mod:`.cartesian_dmp`   position + orientation DMP (4.1-4.4) with per-step hooks
:mod:`.nonholonomic`    UK coupling term, blade-plane projection, optimised orientation (4.15-4.21)
:mod:`.demonstration`   tracker poses to blade demonstrations (4.4.2, 4.20)
:mod:`.medium`          torque-based medium classifier, correction law, two-medium simulator (ch. 3)
:mod:`.sawing`          nominal/behaviour split, AR(2) behaviour, rho-driven generator (6.1-6.4)
:mod:`.phantom`         SIMULATED phantom: blade trajectory to excision force (Maxwell, slice/push)
:mod:`.bayesopt`        GP (Matern 5/2) with expected improvement over rho, ask/tell state (6.6-6.8)
"""
