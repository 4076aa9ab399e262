within ExoVSA.Exoskeleton;
package Functions "Driver mapping of thesis Eq. 6.2 (inverted)"
  function quantisedDuty "Duty after quantisation to pwm_resolution levels (input_mode 2), else 0"
    input Integer input_mode;
    input Real duty;
    input Integer pwm_resolution;
    output Real duty_quantised;
  algorithm
    if input_mode == 2 then
      duty_quantised := floor(min(max(duty, 0.0), 1.0) * (pwm_resolution - 1) + 0.5) / (pwm_resolution - 1);
    else
      duty_quantised := 0.0;
    end if;
  end quantisedDuty;

  function motorCurrent "Motor current of the ESCON in current mode: i_cmd clamped (input_mode 1) or from the quantised duty and dir (input_mode 2, Eq. 6.2 inverted); 0 when not enabled"
    input Integer input_mode;
    input Real i_cmd;
    input Real duty;
    input Boolean dir;
    input Boolean enable;
    input Real I_max;
    input Integer pwm_resolution;
    input Real duty_zero;
    input Real duty_threshold;
    output Real i_motor;
  protected
    Real dq;
    Real magnitude;
  algorithm
    i_motor := 0.0;
    dq := 0.0;
    magnitude := 0.0;
    if enable then
      if input_mode == 2 then
        dq := floor(min(max(duty, 0.0), 1.0) * (pwm_resolution - 1) + 0.5) / (pwm_resolution - 1);
        if dq >= duty_threshold then
          magnitude := min(max((dq - duty_zero) * I_max, 0.0), I_max);
          i_motor := if dir then magnitude else -magnitude;
        end if;
      else
        i_motor := min(max(i_cmd, -I_max), I_max);
      end if;
    end if;
  end motorCurrent;
end Functions;
