//! Depth-sensor controls of [`RealSenseCamera`] over the depth extension unit
//! (reference/realsense.md §3): laser power (selector 4, u16 mW) with the range the device
//! reports (GET_MIN / GET_MAX / GET_RES), and the emitter read-back (selector 2).

use super::{EmitterMode, RealSenseCamera};
use crate::camera::realsense::hwm::{DEPTH_XU_UNIT, XU_SELECTOR_EMITTER, XU_SELECTOR_LASER_POWER};
use crate::camera::realsense::transport::{UvcTransport, XuQuery};
use crate::camera::CameraError;

/// Laser power range the device reports, mW.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LaserPowerRange {
    /// Lowest setting.
    pub min_mw: u16,
    /// Highest setting.
    pub max_mw: u16,
    /// Step between settings (0 or 1: any value).
    pub step_mw: u16,
}

impl LaserPowerRange {
    /// Whether `mw` is a setting the device accepts.
    pub fn contains(&self, mw: u16) -> bool {
        let on_step = self.step_mw <= 1 || (mw - self.min_mw.min(mw)).is_multiple_of(self.step_mw);
        (self.min_mw..=self.max_mw).contains(&mw) && on_step
    }
}

impl<T: UvcTransport> RealSenseCamera<T> {
    fn xu_u16(&mut self, selector: u8, query: XuQuery, what: &str) -> Result<u16, CameraError> {
        let mut buf = [0u8; 2];
        self.transport
            .xu_query(DEPTH_XU_UNIT, selector, query, &mut buf)
            .map_err(|e| self.map_transport(what, e))?;
        Ok(u16::from_le_bytes(buf))
    }

    /// The laser power range (GET_MIN / GET_MAX / GET_RES of selector 4).
    ///
    /// # Errors
    /// Transport failures; `Protocol` when the device reports min > max.
    pub fn laser_power_range(&mut self) -> Result<LaserPowerRange, CameraError> {
        let sel = XU_SELECTOR_LASER_POWER;
        let min_mw = self.xu_u16(sel, XuQuery::GetMin, "reading the laser power minimum")?;
        let max_mw = self.xu_u16(sel, XuQuery::GetMax, "reading the laser power maximum")?;
        let step_mw = self.xu_u16(sel, XuQuery::GetRes, "reading the laser power step")?;
        if min_mw > max_mw {
            return Err(CameraError::Unsupported(format!(
                "device reports laser power range {min_mw}..{max_mw} mW"
            )));
        }
        Ok(LaserPowerRange { min_mw, max_mw, step_mw })
    }

    /// Current laser power, mW.
    ///
    /// # Errors
    /// Transport failures.
    pub fn laser_power_mw(&mut self) -> Result<u16, CameraError> {
        self.xu_u16(XU_SELECTOR_LASER_POWER, XuQuery::GetCur, "reading the laser power")
    }

    /// Sets the laser power after checking it against [`Self::laser_power_range`].
    ///
    /// # Errors
    /// `Unsupported` outside the range or off its step; transport failures.
    pub fn set_laser_power_mw(&mut self, mw: u16) -> Result<(), CameraError> {
        let range = self.laser_power_range()?;
        if !range.contains(mw) {
            return Err(CameraError::Unsupported(format!(
                "laser power {mw} mW outside {}..{} mW (step {})",
                range.min_mw, range.max_mw, range.step_mw
            )));
        }
        self.transport
            .xu_set(DEPTH_XU_UNIT, XU_SELECTOR_LASER_POWER, &mw.to_le_bytes())
            .map_err(|e| self.map_transport("setting the laser power", e))
    }

    /// The projector mode the device reports.
    ///
    /// # Errors
    /// Transport failures; `Protocol` for a mode byte outside 0..=2.
    pub fn emitter(&mut self) -> Result<EmitterMode, CameraError> {
        let mut buf = [0u8; 1];
        self.transport
            .xu_get(DEPTH_XU_UNIT, XU_SELECTOR_EMITTER, &mut buf)
            .map_err(|e| self.map_transport("reading the emitter mode", e))?;
        match buf[0] {
            0 => Ok(EmitterMode::Off),
            1 => Ok(EmitterMode::Laser),
            2 => Ok(EmitterMode::Auto),
            other => Err(CameraError::Unsupported(format!("emitter mode byte {other}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::collections::HashMap;
    use std::time::Duration;

    use super::*;
    use crate::camera::realsense::transport::{
        RawFrame, StreamRequest, TransportError, UsbIdentity,
    };
    use crate::camera::realsense::RealSenseConfig;

    /// Selector → (min, max, res, cur) of a u16 control, and the emitter byte.
    #[derive(Default)]
    struct Controls {
        laser: (u16, u16, u16, u16),
        emitter: u8,
        sets: HashMap<u8, Vec<u8>>,
        unplugged: bool,
    }

    impl UvcTransport for Controls {
        fn open(&mut self) -> Result<UsbIdentity, TransportError> {
            Err(TransportError::NotFound("not used".into()))
        }
        fn close(&mut self) {}
        fn xu_set(&mut self, unit: u8, sel: u8, data: &[u8]) -> Result<(), TransportError> {
            assert_eq!(unit, DEPTH_XU_UNIT);
            if self.unplugged {
                return Err(TransportError::Disconnected);
            }
            if sel == XU_SELECTOR_LASER_POWER {
                self.laser.3 = u16::from_le_bytes([data[0], data[1]]);
            }
            self.sets.insert(sel, data.to_vec());
            Ok(())
        }
        fn xu_get(&mut self, unit: u8, sel: u8, data: &mut [u8]) -> Result<(), TransportError> {
            self.xu_query(unit, sel, XuQuery::GetCur, data)
        }
        fn xu_query(
            &mut self,
            _unit: u8,
            sel: u8,
            query: XuQuery,
            data: &mut [u8],
        ) -> Result<(), TransportError> {
            if self.unplugged {
                return Err(TransportError::Disconnected);
            }
            if sel == XU_SELECTOR_EMITTER {
                data[0] = self.emitter;
                return Ok(());
            }
            let (min, max, res, cur) = self.laser;
            let v = match query {
                XuQuery::GetMin => min,
                XuQuery::GetMax => max,
                XuQuery::GetRes => res,
                XuQuery::GetCur => cur,
                XuQuery::SetCur => return self.xu_set(DEPTH_XU_UNIT, sel, data),
                _ => return Err(TransportError::Rejected("query".into())),
            };
            data.copy_from_slice(&v.to_le_bytes());
            Ok(())
        }
        fn start_streams(&mut self, _: &[StreamRequest]) -> Result<(), TransportError> {
            Ok(())
        }
        fn stop_streams(&mut self) -> Result<(), TransportError> {
            Ok(())
        }
        fn read_frame(&mut self, _: Duration) -> Result<Option<RawFrame>, TransportError> {
            Ok(None)
        }
    }

    fn camera(c: Controls) -> RealSenseCamera<Controls> {
        RealSenseCamera::new(c, RealSenseConfig::default())
    }

    #[test]
    fn laser_power_is_checked_against_the_device_range() {
        // D415 fixture range 0..360 mW, step 30.
        let mut cam = camera(Controls { laser: (0, 360, 30, 150), ..Controls::default() });
        let range = cam.laser_power_range().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(range, LaserPowerRange { min_mw: 0, max_mw: 360, step_mw: 30 });
        assert_eq!(cam.laser_power_mw().unwrap_or_else(|e| panic!("{e}")), 150);
        cam.set_laser_power_mw(240).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cam.transport().sets.get(&XU_SELECTOR_LASER_POWER), Some(&vec![240, 0]));
        assert_eq!(cam.laser_power_mw().unwrap_or_else(|e| panic!("{e}")), 240);
        assert!(matches!(cam.set_laser_power_mw(390), Err(CameraError::Unsupported(_))));
        assert!(matches!(cam.set_laser_power_mw(245), Err(CameraError::Unsupported(_))));
        assert_eq!(cam.laser_power_mw().unwrap_or_else(|e| panic!("{e}")), 240);
    }

    #[test]
    fn emitter_reads_back_and_unplug_is_a_disconnect() {
        let mut cam = camera(Controls { emitter: 2, ..Controls::default() });
        assert_eq!(cam.emitter().unwrap_or_else(|e| panic!("{e}")), EmitterMode::Auto);
        cam.set_emitter(EmitterMode::Off).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(cam.transport().sets.get(&XU_SELECTOR_EMITTER), Some(&vec![0]));
        let mut cam = camera(Controls { emitter: 7, ..Controls::default() });
        assert!(matches!(cam.emitter(), Err(CameraError::Unsupported(_))));
        let mut cam = camera(Controls { unplugged: true, ..Controls::default() });
        assert!(matches!(cam.laser_power_range(), Err(CameraError::Disconnected { .. })));
    }
}
