"""The instruments and rolls that the simulation tests run on."""

from gyro_nodes.core.instruments import Gyrotachometer, make_instrument
from gyro_nodes.core.roll import RollProcess
from gyro_nodes.core.theory import default_roll_for


def simulation_cases():
    """``(label, instrument, roll)``: the four paper models on their papers' roll, the edge
    cases (a critically damped tachometer: a double pole; a compass with a 1200 s period:
    poles within 1e-5 of 1 at 100 Hz), and harmonic roll."""
    for model in ('gyrotachometer', 'gyrostabilizer', 'gyropendulum', 'gyrocompass'):
        inst = make_instrument(model)
        yield model, inst, default_roll_for(inst)
    inst = Gyrotachometer(T=0.0084, xi=1.0, k=0.02)
    yield 'tachometer xi=1', inst, default_roll_for(inst)
    inst = make_instrument('gyrocompass', {'Tn': 1200.0, 'zeta_n': 0.1})
    yield 'compass Tn=1200', inst, default_roll_for(inst)
    for model in ('gyrostabilizer', 'gyrocompass'):
        roll = RollProcess.from_params(form='harmonic')
        yield f'{model} harmonic', make_instrument(model), roll
