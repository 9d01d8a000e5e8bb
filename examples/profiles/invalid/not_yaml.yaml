# invalid: not YAML (unclosed bracket)
name: [broken
parameters: builtin:parameters
