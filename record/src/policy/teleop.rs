//! Keyboard teleoperation. Each control step the keys pressed since the last one become the
//! action (holding a key repeats it): ↑/↓ move +x/−x (away from / towards the robot base), ←/→
//! move +y/−y, w/s move up/down, space opens or closes the gripper. The operator ends an episode
//! with y (success) or n (failure) — their mark overrides the detector and the episode records
//! that a person labelled it — discards it with x, or quits with q (or Esc).

use crate::observation::Observation;
use crate::policy::{OperatorVerdict, Policy, PolicyError};
use fowm_sim::task::TaskSpec;

/// An episode's time limit under teleoperation, in control steps, when `--max-steps` is not
/// given: longer than the scripted tasks' limits, since a person moves the arm more slowly.
pub const TELEOP_MAX_STEPS: u64 = 300;

/// A key the teleoperator pressed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// ↑
    Up,
    /// ↓
    Down,
    /// ←
    Left,
    /// →
    Right,
    /// Space.
    Space,
    /// Enter.
    Enter,
    /// Esc.
    Esc,
    /// A letter or digit.
    Char(char),
}

/// Where keys come from: the terminal, or a script in tests.
pub trait KeySource: Send {
    /// Every key pressed since the last call, without waiting.
    fn poll(&mut self) -> Vec<Key>;
    /// Waits for the next key press.
    fn wait(&mut self) -> Option<Key>;
}

/// The keyboard policy.
pub struct Teleop {
    spec: TaskSpec,
    keys: Box<dyn KeySource>,
    gripper_open: bool,
    verdict: Option<OperatorVerdict>,
}

impl Teleop {
    /// Teleoperation of `spec` from `keys`.
    pub fn new(spec: TaskSpec, keys: Box<dyn KeySource>) -> Self {
        Teleop {
            spec,
            keys,
            gripper_open: true,
            verdict: None,
        }
    }

    /// Waits between episodes: Enter starts the next one, q or Esc quits (`false`).
    pub fn wait_for_start(&mut self) -> bool {
        loop {
            match self.keys.wait() {
                Some(Key::Enter) => return true,
                Some(Key::Esc) | Some(Key::Char('q')) | None => return false,
                _ => {}
            }
        }
    }

    /// The action for a batch of keys (and any verdict they carry).
    pub fn action_of(&mut self, keys: &[Key]) -> Vec<f32> {
        let mut m = [0.0f32; 3];
        for k in keys {
            match k {
                Key::Up => m[0] += 1.0,
                Key::Down => m[0] -= 1.0,
                Key::Left => m[1] += 1.0,
                Key::Right => m[1] -= 1.0,
                Key::Char('w') => m[2] += 1.0,
                Key::Char('s') => m[2] -= 1.0,
                Key::Space => self.gripper_open = !self.gripper_open,
                Key::Char('y') => self.verdict = Some(OperatorVerdict::Success),
                Key::Char('n') => self.verdict = Some(OperatorVerdict::Failure),
                Key::Char('x') => self.verdict = Some(OperatorVerdict::Discard),
                Key::Char('q') | Key::Esc => self.verdict = Some(OperatorVerdict::Quit),
                _ => {}
            }
        }
        let m = m.map(|v| v.clamp(-1.0, 1.0));
        match self.spec.action_dim() {
            2 => vec![m[0], m[1]],
            _ => vec![m[0], m[1], m[2], if self.gripper_open { 1.0 } else { -1.0 }],
        }
    }
}

impl Policy for Teleop {
    fn name(&self) -> String {
        "teleop:keyboard".into()
    }

    fn reset(&mut self, _seed: u64) {
        self.verdict = None;
        // Reach starts holding the prism; the others with the gripper open.
        self.gripper_open = self.spec.action_dim() != 2;
    }

    fn act(&mut self, _obs: &Observation) -> Result<Vec<f32>, PolicyError> {
        let keys = self.keys.poll();
        Ok(self.action_of(&keys))
    }

    fn verdict(&mut self) -> Option<OperatorVerdict> {
        self.verdict.take()
    }
    fn ready(&mut self) -> bool {
        self.wait_for_start()
    }
}

/// Keys from the terminal, in raw mode while this lives.
pub struct TerminalKeys {
    _raw: RawMode,
}

struct RawMode;

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

impl TerminalKeys {
    /// Puts the terminal in raw mode (restored on drop); fails without a terminal.
    pub fn open() -> std::io::Result<Self> {
        crossterm::terminal::enable_raw_mode()?;
        Ok(TerminalKeys { _raw: RawMode })
    }

    fn key(ev: crossterm::event::Event) -> Option<Key> {
        use crossterm::event::{Event, KeyCode, KeyEventKind, KeyModifiers};
        let Event::Key(k) = ev else { return None };
        if k.kind == KeyEventKind::Release {
            return None;
        }
        if k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c') {
            return Some(Key::Esc);
        }
        Some(match k.code {
            KeyCode::Up => Key::Up,
            KeyCode::Down => Key::Down,
            KeyCode::Left => Key::Left,
            KeyCode::Right => Key::Right,
            KeyCode::Enter => Key::Enter,
            KeyCode::Esc => Key::Esc,
            KeyCode::Char(' ') => Key::Space,
            KeyCode::Char(c) => Key::Char(c.to_ascii_lowercase()),
            _ => return None,
        })
    }
}

impl KeySource for TerminalKeys {
    fn poll(&mut self) -> Vec<Key> {
        let mut out = Vec::new();
        while crossterm::event::poll(std::time::Duration::ZERO).unwrap_or(false) {
            if let Ok(ev) = crossterm::event::read() {
                out.extend(Self::key(ev));
            }
        }
        out
    }

    fn wait(&mut self) -> Option<Key> {
        loop {
            match crossterm::event::read() {
                Ok(ev) => {
                    if let Some(k) = Self::key(ev) {
                        return Some(k);
                    }
                }
                Err(_) => return None,
            }
        }
    }
}

/// Keys from a script: one batch per poll (tests, demos).
pub struct ScriptedKeys {
    batches: std::collections::VecDeque<Vec<Key>>,
}

impl ScriptedKeys {
    /// Batches handed out in order, then nothing.
    pub fn new(batches: Vec<Vec<Key>>) -> Self {
        ScriptedKeys {
            batches: batches.into(),
        }
    }
}

impl KeySource for ScriptedKeys {
    fn poll(&mut self) -> Vec<Key> {
        self.batches.pop_front().unwrap_or_default()
    }

    fn wait(&mut self) -> Option<Key> {
        loop {
            let b = self.batches.pop_front()?;
            if let Some(k) = b.first() {
                return Some(*k);
            }
        }
    }
}
