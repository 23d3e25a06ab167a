"""Control: the hybrid inverse-dynamics law (33)/(39) and the torque QP that resolves the
right inverse (JB⁻¹)*."""
