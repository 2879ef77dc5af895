# Held-out validation: token accuracy, cross-entropy and reconstruction MSE (eval mode).
every: 1000           # steps between validations (0: never); one more at the end
batches: 4            # held-out batches per validation
