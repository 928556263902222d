//! A joystick's axes to the controller's 2-D input.

use crate::config::BridgeParams;
use crate::error::{Error, Result};

/// The person's low-dimensional input u_t from a `Joy` message's `axes`:
/// `None` inside the radial deadzone (the person is not pushing: hold still),
/// else the two configured axes, their length rescaled from the deadzone's
/// edge (`(r - d) / (1 - d)`, so the input grows continuously from zero) and
/// each multiplied by its scale. Axes beyond +-1 are clipped to the unit disc.
pub fn joystick_input(
    params: &BridgeParams,
    topic: &str,
    axes: &[f32],
) -> Result<Option<[f64; 2]>> {
    let mut v = [0.0f64; 2];
    for (k, &i) in params.axes.iter().enumerate() {
        let Some(&a) = axes.get(i) else {
            return Err(Error::BadMessage {
                topic: topic.to_owned(),
                reason: format!(
                    "axes has {} entries; axis {i} is configured (--axes)",
                    axes.len()
                ),
            });
        };
        if !a.is_finite() {
            return Err(Error::BadMessage {
                topic: topic.to_owned(),
                reason: format!("axes[{i}] = {a} is not finite"),
            });
        }
        v[k] = f64::from(a);
    }
    let r = v[0].hypot(v[1]);
    if r <= params.deadzone {
        return Ok(None);
    }
    let gain = (r.min(1.0) - params.deadzone) / (1.0 - params.deadzone) / r;
    Ok(Some([
        v[0] * gain * params.axis_scale[0],
        v[1] * gain * params.axis_scale[1],
    ]))
}

/// Whether the confirm button is down in a `Joy` message's `buttons`.
pub fn confirm_pressed(params: &BridgeParams, buttons: &[i32]) -> bool {
    buttons.get(params.confirm_button).is_some_and(|b| *b != 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> BridgeParams {
        BridgeParams {
            axis_scale: [1.0, -2.0],
            deadzone: 0.2,
            ..Default::default()
        }
    }

    #[test]
    fn inside_the_deadzone_is_no_input_and_outside_it_grows_from_zero() {
        assert_eq!(joystick_input(&p(), "/joy", &[0.1, 0.1]).ok(), Some(None));
        let just = joystick_input(&p(), "/joy", &[0.2001, 0.0]).ok().flatten();
        assert!(just.is_some_and(|u| u[0] > 0.0 && u[0] < 1e-3), "{just:?}");
        let full = joystick_input(&p(), "/joy", &[0.0, 1.0, 0.5])
            .ok()
            .flatten();
        assert_eq!(
            full.map(|u| [u[0].abs(), u[1]]),
            Some([0.0, -2.0]),
            "scale and sign"
        );
        let beyond = joystick_input(&p(), "/joy", &[3.0, 4.0]).ok().flatten();
        let b = beyond.unwrap_or_default();
        assert!(
            (b[0].hypot(b[1] / 2.0) - 1.0).abs() < 1e-12,
            "clipped to the unit disc"
        );
        assert!(
            (b[0] / (b[1] / -2.0) - 0.75).abs() < 1e-12,
            "direction kept"
        );
    }

    #[test]
    fn missing_or_non_finite_axes_are_refused_by_topic_and_index() {
        let e = joystick_input(&p(), "/joy", &[0.5])
            .err()
            .map(|e| e.to_string());
        assert_eq!(
            e.as_deref(),
            Some("/joy: axes has 1 entries; axis 1 is configured (--axes)")
        );
        let e = joystick_input(&p(), "/joy", &[0.5, f32::NAN])
            .err()
            .map(|e| e.to_string());
        assert_eq!(e.as_deref(), Some("/joy: axes[1] = NaN is not finite"));
    }

    #[test]
    fn the_confirm_button_is_read_where_configured() {
        let p = BridgeParams {
            confirm_button: 2,
            ..Default::default()
        };
        assert!(confirm_pressed(&p, &[0, 0, 1]));
        assert!(!confirm_pressed(&p, &[1, 1, 0]));
        assert!(!confirm_pressed(&p, &[1]));
    }
}
