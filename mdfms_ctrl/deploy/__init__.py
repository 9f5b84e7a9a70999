"""Exports for the machine: command tables and controllers as portable C; the plant as an FMU.

``c_source``  C source text the exports share: constant arrays
``daqp_c``   the MPC's QP on the vendored DAQP in the C export
``codegen``  the MPC as C: OSQP's generated embedded solver (or DAQP) and the loop around it
``export``   command tables, the LQG and the MPC as C, for a drive, a PLC or a microcontroller
``fmu``      the design's plant as an FMI 2.0 co-simulation FMU in C (``export --plant``)
``fmu_plant``  a controller against a plant FMU you bring (``move --plant-fmu``)
"""
