# invalid: the relation names a parameter the space does not declare
name: unknown-in-relation
parameters:
  parameters:
    v_max: {unit: m/s, min: 0, max: 6, default: 3}
  relations:
    - v_min + 0.5 <= v_max
