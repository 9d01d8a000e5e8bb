# invalid: the parameter space file does not exist
name: missing-file
parameters: ./no_such_parameter_space.yaml
