# A ground robot with a forward-looking RGB camera only: keyframes tuned for
# slow forward motion along rows (small parallax per frame, so a lower threshold).
keyframes:
  min_parallax_px: 14.0
  max_gap_s: 4.0
