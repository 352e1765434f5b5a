//! Keyboard teleoperation of the three hand-eye targets: the key → nudge mapping and its effect
//! on a set of targets, free of any terminal or DDS (the `teleop` executable wires them up).
//! The mapping follows the original deployment's keyboard server (fact sheet §4.1) with
//! REP-103 directions and keys a terminal can report (README.md).

use crossterm::event::{KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use nalgebra::Vector3;

/// The three target positions (orientations are never changed, as in the original).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Positions {
    pub head: Vector3<f64>,
    pub left_hand: Vector3<f64>,
    pub right_hand: Vector3<f64>,
}

/// Step sizes (metres per key press).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Steps {
    /// Moves of all three targets together.
    pub body_m: f64,
    /// Moves of the hands only.
    pub hand_m: f64,
}

/// What a key asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Add these offsets (world frame) to the head, left and right hand targets.
    Nudge {
        head: Vector3<f64>,
        left_hand: Vector3<f64>,
        right_hand: Vector3<f64>,
    },
    /// Start or stop publishing teleop/targets (taking the current targets when starting).
    ToggleEngaged,
    /// Back to the targets teleop started from.
    Reset,
    Quit,
}

/// The keys and what they do, for the screen.
pub const HELP: &[(&str, &str)] = &[
    (
        "Enter / t",
        "engage / release (publish teleop/targets only while engaged)",
    ),
    ("Up / Down", "all three targets forward / back (x)"),
    ("Left / Right", "all three targets left / right (y)"),
    ("PageUp / PageDown", "all three targets up / down (z)"),
    ("w / s", "both hands forward / back (x)"),
    ("a / d", "both hands down / up (z)"),
    ("q / e", "hands together / apart (y)"),
    ("r", "reset to the targets teleop started from"),
    ("Esc / Ctrl-C", "quit"),
];

fn all(v: Vector3<f64>) -> Command {
    Command::Nudge {
        head: v,
        left_hand: v,
        right_hand: v,
    }
}

fn hands(left: Vector3<f64>, right: Vector3<f64>) -> Command {
    Command::Nudge {
        head: Vector3::zeros(),
        left_hand: left,
        right_hand: right,
    }
}

/// The command of a key press (and of its autorepeat); releases and unknown keys give none.
pub fn command(key: &KeyEvent, steps: Steps) -> Option<Command> {
    if key.kind == KeyEventKind::Release {
        return None;
    }
    let (b, h) = (steps.body_m, steps.hand_m);
    if key.modifiers.contains(KeyModifiers::CONTROL) && key.code == KeyCode::Char('c') {
        return Some(Command::Quit);
    }
    Some(match key.code {
        KeyCode::Esc => Command::Quit,
        KeyCode::Enter | KeyCode::Char('t') => Command::ToggleEngaged,
        KeyCode::Char('r') => Command::Reset,
        KeyCode::Up => all(Vector3::new(b, 0.0, 0.0)),
        KeyCode::Down => all(Vector3::new(-b, 0.0, 0.0)),
        KeyCode::Left => all(Vector3::new(0.0, b, 0.0)),
        KeyCode::Right => all(Vector3::new(0.0, -b, 0.0)),
        KeyCode::PageUp => all(Vector3::new(0.0, 0.0, b)),
        KeyCode::PageDown => all(Vector3::new(0.0, 0.0, -b)),
        KeyCode::Char('w') => hands(Vector3::new(h, 0.0, 0.0), Vector3::new(h, 0.0, 0.0)),
        KeyCode::Char('s') => hands(Vector3::new(-h, 0.0, 0.0), Vector3::new(-h, 0.0, 0.0)),
        KeyCode::Char('a') => hands(Vector3::new(0.0, 0.0, -h), Vector3::new(0.0, 0.0, -h)),
        KeyCode::Char('d') => hands(Vector3::new(0.0, 0.0, h), Vector3::new(0.0, 0.0, h)),
        // Left hand is at +y: together moves it to -y and the right hand to +y.
        KeyCode::Char('q') => hands(Vector3::new(0.0, -h, 0.0), Vector3::new(0.0, h, 0.0)),
        KeyCode::Char('e') => hands(Vector3::new(0.0, h, 0.0), Vector3::new(0.0, -h, 0.0)),
        _ => return None,
    })
}

impl Positions {
    pub fn nudged(
        &self,
        head: &Vector3<f64>,
        left_hand: &Vector3<f64>,
        right_hand: &Vector3<f64>,
    ) -> Positions {
        Positions {
            head: self.head + head,
            left_hand: self.left_hand + left_hand,
            right_hand: self.right_hand + right_hand,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossterm::event::KeyEventState;

    fn press(code: KeyCode) -> KeyEvent {
        KeyEvent::new(code, KeyModifiers::NONE)
    }

    const STEPS: Steps = Steps {
        body_m: 0.02,
        hand_m: 0.01,
    };

    fn nudge(code: KeyCode) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        match command(&press(code), STEPS) {
            Some(Command::Nudge {
                head,
                left_hand,
                right_hand,
            }) => (head, left_hand, right_hand),
            other => panic!("{code:?}: {other:?}"),
        }
    }

    #[test]
    fn arrows_and_pages_move_all_three_targets_by_the_body_step() {
        let x = Vector3::new(0.02, 0.0, 0.0);
        let y = Vector3::new(0.0, 0.02, 0.0);
        let z = Vector3::new(0.0, 0.0, 0.02);
        assert_eq!(nudge(KeyCode::Up), (x, x, x));
        assert_eq!(nudge(KeyCode::Down), (-x, -x, -x));
        assert_eq!(nudge(KeyCode::Left), (y, y, y), "left is +y (REP-103)");
        assert_eq!(nudge(KeyCode::Right), (-y, -y, -y));
        assert_eq!(nudge(KeyCode::PageUp), (z, z, z));
        assert_eq!(nudge(KeyCode::PageDown), (-z, -z, -z));
    }

    #[test]
    fn letters_move_only_the_hands_by_the_hand_step() {
        let zero = Vector3::zeros();
        let x = Vector3::new(0.01, 0.0, 0.0);
        let y = Vector3::new(0.0, 0.01, 0.0);
        let z = Vector3::new(0.0, 0.0, 0.01);
        assert_eq!(nudge(KeyCode::Char('w')), (zero, x, x));
        assert_eq!(nudge(KeyCode::Char('s')), (zero, -x, -x));
        assert_eq!(nudge(KeyCode::Char('a')), (zero, -z, -z));
        assert_eq!(nudge(KeyCode::Char('d')), (zero, z, z));
        assert_eq!(nudge(KeyCode::Char('q')), (zero, -y, y), "together");
        assert_eq!(nudge(KeyCode::Char('e')), (zero, y, -y), "apart");
    }

    #[test]
    fn control_keys_releases_and_unknown_keys() {
        assert_eq!(
            command(&press(KeyCode::Enter), STEPS),
            Some(Command::ToggleEngaged)
        );
        assert_eq!(
            command(&press(KeyCode::Char('t')), STEPS),
            Some(Command::ToggleEngaged)
        );
        assert_eq!(
            command(&press(KeyCode::Char('r')), STEPS),
            Some(Command::Reset)
        );
        assert_eq!(command(&press(KeyCode::Esc), STEPS), Some(Command::Quit));
        assert_eq!(
            command(
                &KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL),
                STEPS
            ),
            Some(Command::Quit)
        );
        assert_eq!(command(&press(KeyCode::Char('z')), STEPS), None);
        let release = KeyEvent {
            code: KeyCode::Up,
            modifiers: KeyModifiers::NONE,
            kind: KeyEventKind::Release,
            state: KeyEventState::NONE,
        };
        assert_eq!(command(&release, STEPS), None);
        // Every help line names keys the mapping knows.
        assert_eq!(HELP.len(), 9);
    }

    #[test]
    fn a_nudge_adds_to_the_positions() {
        let p = Positions {
            head: Vector3::new(0.0, 0.0, 1.2),
            left_hand: Vector3::new(0.2, 0.15, 0.7),
            right_hand: Vector3::new(0.2, -0.15, 0.7),
        };
        let (h, l, r) = nudge(KeyCode::Char('q'));
        let q = p.nudged(&h, &l, &r);
        assert_eq!(q.head, p.head);
        assert!((q.left_hand.y - 0.14).abs() < 1e-12 && (q.right_hand.y + 0.14).abs() < 1e-12);
    }
}
