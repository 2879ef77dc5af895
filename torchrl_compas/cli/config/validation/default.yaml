# Held-out validation: token accuracy, cross-entropy and reconstruction MSE (eval mode).
every: 1000           # steps between validations (0: never); one more at the end
batches: 4            # held-out batches per validation
final_eval: true      # evaluate at the end: metrics.json, report.md, slot_masks.png, rollout.png
horizons: [1, 5, 10]  # prediction horizons of the final evaluation
pool_size: null       # ranking pool (null: every eval episode; 30: the public code's)
ties: pessimistic     # pessimistic | optimistic (the public code's rule)
curve_horizons: []    # also rank these horizons on the final protocol at every validation (val/hits_at_1_hH; docs/ time-to-quality plot)
