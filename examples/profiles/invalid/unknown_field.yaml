# invalid: `horizn` is not an MPC setting (typo for `horizon`)
name: typo
parameters: builtin:parameters
mpc:
  horizn: 40
