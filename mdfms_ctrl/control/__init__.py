"""Controllers: reference moves, shapers, LQG, MPC, planners and the on-line re-planner.

Modules in the order of their dependencies (each imports only those above it and ``model``):

``moves``          rest-to-rest reference moves and their supply-frequency commands
``shaping``        input shapers (ZV ... three-hump EI), multi-mode and sample-aligned
``tuning``         the rules of every default: sample times, horizons, roll-offs, tip bound, EI's V
``lqg``            LQR/LQG with integral action and a Kalman filter
``interior_point`` QPs (and cones) to high accuracy with Clarabel, duals in OSQP's convention
``daqp_qp``        the condensed MPC QP on DAQP, the dual active-set solver (a second solver)
``qp_checks``      the MPC's check of a solver's answer, compiled (numba)
``mpc``            model-predictive control on OSQP or DAQP (condensed QP, safe fallback)
``mpc_reference``  the same QP in the textbook sparse OSQP layout and in cvxpy (tests, benchmarks)
``plan_cache``     the on-disk cache of minimum-time plans (a key that holds all they depend on)
``band_planner``   the robust plan's condensed form and its interior-point method
``drive_inversion`` the commands that make the dq machine give a plan's torque (its flux lag)
``vf_inversion``   a plan's command corrected on the plain V/f inverter's machine, whole move
``lazy_rows``      the planning QP's rows, solved with the far-off limits left out until broken
``planner``        one long-horizon QP for a whole move; minimum-time search
``limits``         the machine's own limits: rigid, vibration-free and robust minimum times, by LP
``adaptive``       the adaptive MPC: a bank of plans and MPCs, a supervisor that identifies the arm
``estimation``     the on-line estimate of the arm from the strain of a move under way
``latency``        how long the re-planner's work takes (a model or the wall clock), late work
``rebase``         a move under way: committed commands, re-plans of its rest, rebases, limits
``replanning``     the MPC that estimates the arm from the strain during the move and re-plans
``spec``           the move a controller is made for, and the defaults taken from the design
``planned``        the controllers built on minimum-time plans: mpc-plan, robust-plan, the bank, mpc
``controllers``    named controllers on a design, and a move simulated under one
``cycles``         pick-and-place cycles: moves between stops, dwells, payloads, segment by segment
``bands``          robustness bands: the first-mode errors over which a controller does its job
"""
