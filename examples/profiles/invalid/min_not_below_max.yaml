# invalid: a_max's min equals its max
name: empty-range
parameters:
  parameters:
    a_max: {unit: m/s^2, min: 3, max: 3, default: 3}
    a_min: {unit: m/s^2, min: -5, max: 0, default: -2}
