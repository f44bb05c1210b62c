# F0 (§4.2): the whole cloud downsampled at the near-peripheral voxel size (E = 18°).
# Acuity model MAR(E) = m·E + MAR0 (Eq. 1). A sampled region uses the voxel size
# v = d0·tan(MAR0)·MAR(E)/MAR0 (Eq. 8–12) at E = voxel_eccentricity_deg; d0 is the distance from the
# eye to the centroid of the points inside the 5° fovea cone. Eccentricities are half-angles (deg).
name: F0
acuity: {slope_deg_per_deg: 0.022, mar0_arcmin: 1.0}
regions:
  - {name: whole, eccentricity_deg: [0, 180], sampled: true, voxel_eccentricity_deg: 18}
# Codec: positions on a 1 mm grid in the fovea and on max(1 mm, voxel / 4) in sampled regions (error
# <= voxel / 8 an axis, below what the eye resolves there); colour lossless in the fovea and cut to
# 6 bits a channel in sampled regions (FREF keeps 5 bits everywhere).
codec: {name: fovea, voxel_divisor: 4, sampled_color_bits: 6}
