"""What the service offers: motion models, shapes and sensors (``GET /v1/models``)."""

from __future__ import annotations

from occrisk import wire

from ..engine import motion

_DESCRIPTIONS = {
    "unicycle": "x' = x + s_v v cos(phi) dt, y' = y + s_v v sin(phi) dt, phi' = phi + s_w omega dt",
    "bicycle": "kinematic bicycle: phi' = phi + v tan(steering) / wheelbase dt",
    "point": "holonomic point: x' = x + vx dt, y' = y + vy dt",
    "linear": "x' = A x + B u with user-given A (n x n), B (n x m); position is x0, x1",
}


def models_response() -> wire.ModelsResponse:
    """Motion models with their state, control and parameter names; shapes; sensors."""
    infos = []
    for name, cls in motion.MOTION_MODELS.items():
        if cls is motion.LinearModel:
            state, control, nominal = ["x0", "...", "x(n-1)"], ["u0", "...", "u(m-1)"], {}
        else:
            model = cls(dt=1.0)
            state, control = list(model.state_names), list(model.control_names)
            values = model.nominal_parameters.tolist()
            nominal = dict(zip(model.parameter_names, values, strict=True))
            if cls is motion.Bicycle:
                nominal = {"wheelbase": None}  # no default: the caller must give it
        infos.append(
            wire.ModelInfo(
                name=name,
                state=state,
                control=control,
                parameters=nominal,
                linear=cls.linear,
                description=_DESCRIPTIONS[name],
            )
        )
    return wire.ModelsResponse(
        motion_models=infos, shapes=["circle", "rectangle", "polygon"], sensors=["range_bearing"]
    )
