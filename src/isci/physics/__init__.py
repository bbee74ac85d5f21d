"""Physics layer: pure, vectorised functions of the optical channel and the receiver.

- :mod:`isci.physics.lambertian`: Lambertian order, semi-angle, concentrator gain (Eq. 1-2).
- :mod:`isci.physics.channel`: line-of-sight DC gain (Eq. 1-2).
- :mod:`isci.physics.photometry`: horizontal illuminance per watt (Eq. 3).
- :mod:`isci.physics.noise`: shot and thermal noise, SNR and its inverse (Komine 2004).

Units are SI (optical power in W, illuminance in lx); angles are radians.
"""
