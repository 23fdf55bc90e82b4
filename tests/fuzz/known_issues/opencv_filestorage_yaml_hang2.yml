%YAML:1.
 a:]
2: -
