//! Sound in air: the speed of sound and the ISO 9613-1 absorption, the physics that the
//! simulated array renders with and that the beam former assumes from each frame's measured air
//! temperature. One definition for both, so that they can only differ by what was measured.

/// Speed of sound in dry air, `331.3 sqrt(1 + T / 273.15)` m/s, for an air temperature in C.
pub fn speed_of_sound_m_per_s(temperature_c: f64) -> f64 {
    331.3 * (1.0 + temperature_c / 273.15).sqrt()
}

/// Air temperatures the models accept, C (outside this the formulas above are extrapolated).
pub const MIN_AIR_TEMPERATURE_C: f64 = -50.0;
pub const MAX_AIR_TEMPERATURE_C: f64 = 60.0;

/// Whether `temperature_c` is a finite air temperature the models accept.
pub fn air_temperature_ok(temperature_c: f64) -> bool {
    temperature_c > MIN_AIR_TEMPERATURE_C && temperature_c < MAX_AIR_TEMPERATURE_C
}

/// Pure-tone atmospheric absorption coefficient of ISO 9613-1:1993 (equations 3 to 5 and
/// Annex B for the water-vapour concentration), in dB per metre.
pub fn air_absorption_db_per_m(
    frequency_hz: f64,
    temperature_c: f64,
    relative_humidity_pct: f64,
    pressure_pa: f64,
) -> f64 {
    let t = temperature_c + 273.15;
    let t0 = 293.15; // reference temperature
    let t01 = 273.16; // triple-point isotherm
    let pr = 101_325.0; // reference pressure
    let pa = pressure_pa / pr;
    let c = -6.8346 * (t01 / t).powf(1.261) + 4.6151;
    let psat = 10f64.powf(c);
    let h = relative_humidity_pct * psat / pa; // molar concentration of water vapour, %
    let fro = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h));
    let frn = pa
        * (t / t0).powf(-0.5)
        * (9.0 + 280.0 * h * (-4.170 * ((t / t0).powf(-1.0 / 3.0) - 1.0)).exp());
    let f2 = frequency_hz * frequency_hz;
    8.686
        * f2
        * (1.84e-11 / pa * (t / t0).sqrt()
            + (t / t0).powf(-2.5)
                * (0.01275 * (-2239.1 / t).exp() / (fro + f2 / fro)
                    + 0.1068 * (-3352.0 / t).exp() / (frn + f2 / frn)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_of_sound_at_reference_temperatures() {
        assert!((speed_of_sound_m_per_s(0.0) - 331.3).abs() < 1e-12);
        assert!((speed_of_sound_m_per_s(20.0) - 343.2146).abs() < 1e-3);
        // About 0.58 m/s per C near room temperature.
        let slope = speed_of_sound_m_per_s(25.0) - speed_of_sound_m_per_s(24.0);
        assert!((slope - 0.581).abs() < 0.003, "{slope}");
    }

    #[test]
    fn absorption_matches_iso_9613_reference_values() {
        // ISO 9613-2 Table 2 (computed from ISO 9613-1 at exact mid-band frequencies), dB/km.
        let bands = [
            1000.0,
            1000.0 * 10f64.powf(0.3),
            1000.0 * 10f64.powf(0.6),
            1000.0 * 10f64.powf(0.9),
        ];
        let rows = [
            (20.0, [5.0, 9.0, 22.9, 76.6]),
            (10.0, [3.7, 9.7, 32.8, 117.0]),
        ];
        for (t, vals) in rows {
            for (f, want) in bands.iter().zip(vals) {
                let got = air_absorption_db_per_m(*f, t, 70.0, 101_325.0) * 1000.0;
                assert!(
                    (got - want).abs() <= 0.06 + 0.005 * want,
                    "{t} C {f} Hz: {got} dB/km vs {want}"
                );
            }
        }
        let a40 = air_absorption_db_per_m(40_000.0, 20.0, 50.0, 101_325.0);
        assert!((a40 - 1.32).abs() < 0.03, "40 kHz: {a40} dB/m");
    }

    #[test]
    fn temperature_range_refuses_nan() {
        assert!(air_temperature_ok(20.0));
        assert!(!air_temperature_ok(f64::NAN));
        assert!(!air_temperature_ok(80.0));
    }
}
