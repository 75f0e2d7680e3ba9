//! The trinocular rig and the laser–camera calibration.
