"""The rig: its records, excitation tests it can safely run, and calibration from them.

``records``        records of a rig's measurements: the CSV format, read, written, checked
``excitation``     excitation tests a rig can safely run, for identification
``response``       the arm's response to a record's measured motion: the model the fit compares
``information``    what a record can tell: travel, strain level, noise, modes excited, Fisher rank
``result``         what an identification found: the calibrated design, estimates, intervals
``drive_fit``      the drive's stage: the command to the measured slider position
``identification`` grey-box identification of the arm from records: a calibrated design
"""
