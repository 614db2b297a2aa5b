"""The automated routine's orchestration: the layer above the core and the drivers.

It drives a :class:`~armcal.drivers.controller.base.RobotController` and a
:class:`~armcal.drivers.camera.base.Camera` through steps 0-7 (docs/routine.md), records the
session, writes the report, and replays recorded sessions. The numbers it computes come from
:mod:`armcal.calibration`; the commands in :mod:`armcal.tools` are thin over it.

:meth:`runner.Routine.run` is the list of stages; each stage is a function of its own module
(``start_step``, ``intrinsics_step``, ``hand_eye_step``, ``board_frame_step``, ``sphere_step``,
``identification_step``, ``joint_step``, ``verify_step``) with a frozen result, working
through :class:`run_context.RunContext` and reading :class:`state.RoutineState`
(docs/architecture.md).
"""
