# FREF (§4.2): no foveation; the whole cloud through PCL's octree point-cloud compression (ref. [26]),
# the paper's baseline.
name: FREF
acuity: {slope_deg_per_deg: 0.022, mar0_arcmin: 1.0}
regions:
  - {name: whole, eccentricity_deg: [0, 180], sampled: false}
codec: {name: pcl_octree, profile: MED_RES_ONLINE_COMPRESSION_WITH_COLOR}
