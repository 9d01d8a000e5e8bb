# invalid: qv's default (10) lies outside its range [0, 2] (the reference table's mistake)
name: default-outside-range
parameters:
  parameters:
    qv: {unit: "-", min: 0, max: 2, default: 10}
    v_min: {unit: m/s, min: -2, max: 5, default: 0}
    v_max: {unit: m/s, min: -1, max: 6, default: 3}
  relations:
    - v_min + 0.5 <= v_max
