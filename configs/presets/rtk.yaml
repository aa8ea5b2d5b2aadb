# RTK-grade GNSS (2 cm) in the simulated season.
simulate:
  gnss_noise: rtk
