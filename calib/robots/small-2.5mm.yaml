# A small catheter: 2.5 mm across, a 23 mm bending section (the size of clinical
# catheters; in a 640×480 camera at 200 mm it is 6–9 px wide).
name: small-2.5mm-4-tendon
tendons: 4
length_mm: 23.0
outer_radius_mm: 1.25
tendon_offset_mm: 0.8
youngs_modulus_mpa: 5.9
