"""The controller's and the arm's per-sample logic, without ROS: what the nodes call.

- `limits`: the effort and rate limiter (one function, over a batch axis too);
- `loop_stats`: what the controller measures of an iteration's loop, and whether it is valid;
- `trial`: what a trial does after an iteration (next, run again, abort), the trial manager's
  and `etilc offline`'s rule;
- `controller`: the controller's phase machine and per-sample path (`ControllerCore.on_state`);
- `checkpoint`: the learned memory in a directory, to resume from or replay (`--replay`);
- `hold`: the simulated arm's command hold (`ArmHold`: which command is accepted when, which one
  each step holds, the release and the hold at T, lockstep or realtime) and its realtime tick schedule.
"""
