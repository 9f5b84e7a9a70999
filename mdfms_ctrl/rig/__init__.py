"""The rig: its records, excitation tests it can safely run, and calibration from them.

``records``        records of a rig's measurements: the CSV format, read, written, checked
``excitation``     excitation tests a rig can safely run, for identification
``identification`` grey-box identification of the arm from records: a calibrated design
"""
