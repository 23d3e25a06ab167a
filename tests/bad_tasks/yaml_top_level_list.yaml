# BAD: the document is a YAML list, not a mapping -> expected a mapping at the top level
- hybridtask: 1
- name: crank-free-knob
