# Appearance only: no semantic or instance head.
name: none
parts: {}
