# invalid: the defaults give v_min + 0.5 = 3.5 > v_max = 3
name: defaults-break-relation
parameters:
  parameters:
    v_min: {unit: m/s, min: -2, max: 5, default: 3}
    v_max: {unit: m/s, min: -1, max: 6, default: 3}
  relations:
    - v_min + 0.5 <= v_max
