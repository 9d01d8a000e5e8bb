# invalid: v_max can be at most 2 but the relation needs it 0.5 above v_min >= 2
name: no-feasible-point
parameters:
  parameters:
    v_min: {unit: m/s, min: 2, max: 5, default: 2}
    v_max: {unit: m/s, min: 0, max: 2, default: 2}
  relations:
    - v_min + 0.5 <= v_max
