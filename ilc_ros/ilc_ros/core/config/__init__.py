"""The experiment's configuration: the one schema, typed frozen sections, loading, the YAML dump.

``load_config(path, overrides)`` gives a :class:`Config`; its sections (``cfg.robot``,
``cfg.learning`` ...) are frozen dataclasses whose fields carry the schema's rows.
"""

from ilc_ros.core.config.schema import (
    SCHEMA,
    Config,
    apply_override,
    defaults,
    load_config,
    validate_config,
)
from ilc_ros.core.config.sections import (
    SECTIONS,
    ControllerConfig,
    DesignConfig,
    GraphConfig,
    HardwareConfig,
    LearningConfig,
    LiveConfig,
    PlantConfig,
    RobotConfig,
    SafetyConfig,
    TrajectoryConfig,
    TrialConfig,
)

__all__ = [
    "SCHEMA", "SECTIONS", "Config", "ControllerConfig", "DesignConfig", "GraphConfig",
    "HardwareConfig", "LearningConfig", "LiveConfig", "PlantConfig", "RobotConfig",
    "SafetyConfig", "TrajectoryConfig", "TrialConfig", "apply_override", "defaults",
    "load_config", "validate_config",
]
