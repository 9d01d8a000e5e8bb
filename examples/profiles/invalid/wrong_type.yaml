# invalid: min must be a number and horizon an integer
name: wrong-types
parameters:
  parameters:
    qn: {unit: "-", min: low, max: 100, default: 10}
mpc:
  horizon: forty
