"""The ``armcal`` command line: thin commands over armcal.calibration and armcal.drivers."""
