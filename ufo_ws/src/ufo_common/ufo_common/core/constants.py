"""Physical constants shared by the controller, the estimators and the sim (SI units)."""

# g of the flight stack and the sim, m/s^2: the controller's model and the simulated world use
# the same value, so a hover in the sim needs exactly the thrust the controller expects.
GRAVITY = 9.81

# Standard gravity, m/s^2 per g: the unit of the datasheets' accelerometer figures (ranges,
# sensitivities, noise densities in micro-g). Not the g the vehicle flies in.
STANDARD_GRAVITY = 9.80665
