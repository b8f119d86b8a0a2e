"""IMU aggregation and IMU-based geometry calibration of a ufo platform (paper Section IV)."""
