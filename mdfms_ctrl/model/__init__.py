"""The plant: the design, the arm, the drive, the coupled model and running it.

Modules in the order of their dependencies (each imports only those above it):

``parameters``    design files: load, validate, override (``load_design``)
``beam``          the arm: exact modes, the seed's assumed modes, Rayleigh-Ritz matrices
``drive``         the motor's constants and torque laws, the screw and the load torque
``induction``     the induction machine's equivalent circuit, flux dynamics and inverters
``plant``         the coupled model as python-control systems (``build_model``, ``linear_model``)
``compiled_step`` the simulator's inner loop compiled with numba (for long runs)
``simulate``      a fast fixed-step simulator of the nonlinear plant
``closed_form``   the seed's closed-form responses, as references for the one-way model
``analysis``      frequency responses of every path, resonances, the modal table
``metrics``       move metrics with exact definitions
``closed_loop``   the controller protocol, sensors, drive limits and the closed-loop simulation
"""
