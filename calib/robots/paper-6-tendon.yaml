# The 6-tendon catheter of Dalvand, Nahavandi & Howe (IEEE T-RO 2018), section VI.
# Given by the paper: body length, outer radius, tendon offset, body modulus
# (urethane PMC-780), tendon modulus (Spectra). ASSUMED (not in the paper): the
# tendon diameter of 0.3 mm and a solid section (inner radius 0).
name: paper-6-tendon
tendons: 6
length_mm: 160.0
outer_radius_mm: 6.0
inner_radius_mm: 0.0          # assumed solid
tendon_offset_mm: 3.5
youngs_modulus_mpa: 5.9
tendon:
  youngs_modulus_gpa: 48.9
  diameter_mm: 0.3            # assumed: the paper does not give it
  rest_length_mm: 160.0
