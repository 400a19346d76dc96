# No logger (metrics.json and the printed table only): no _target_.
{}
