# Your own classes: vocab=file vocab.path=my_classes.yaml (or .json, or a scene's classes.json).
# Schema: a list of {name, thing[, prompts: [...]]}, class ids 1..N in order (0 = void), e.g.
#   - {name: wall, thing: false}
#   - {name: chair, thing: true, prompts: [chair, office chair]}
name: file
path: ???
