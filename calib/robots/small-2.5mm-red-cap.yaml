# The small catheter of calib/robots/small-2.5mm.yaml with a rigid red tip cap 2 mm
# long past its bending section (the other lab's catheter): the bending section's
# end is its boundary with the cap (README "Tip caps and markers").
name: small-2.5mm-4-tendon-red-cap
tendons: 4
length_mm: 23.0
outer_radius_mm: 1.25
tendon_offset_mm: 0.8
youngs_modulus_mpa: 5.9
tip_cap_mm: 2.0
