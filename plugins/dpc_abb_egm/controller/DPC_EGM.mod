MODULE DPC_EGM
    ! dpc: the RAPID side of the abb_egm robot. UNTESTED ON A CONTROLLER (see the
    ! plugin's README): written for RobotWare 6.x/7.x with the option Externally Guided
    ! Motion (689-1 / 3124-1) and PC Interface / Socket Messaging; check every
    ! instruction on your version, in manual reduced speed, before anything else.
    !
    ! One motion task: a socket server for the dpc command channel (one ASCII line per
    ! request, "<seq> <COMMAND> [args]" -> "<seq> OK [fields]" | "<seq> ERR <code> <text>",
    ! plugins/dpc_robotlink/protocol.py) and EGM pose guidance in the work object
    ! dpc_wobj (the dpc user frame): TRACK_START runs EGMActPose + EGMRunPose \NoWaitCond,
    ! so this task keeps serving commands while EGM runs; TRACK_STOP runs EGMStop.
    ! Poses on the channel: X Y Z (mm) A B C (deg) = OrientZYX(A, B, C) of the TCP in dpc_wobj.
    ! follow_path: REACH (CalcJointT of a pose), PATH_STREAM (EGM pose mode with the path's
    ! limits: the PC streams the path's poses and corrections), PATH_END [FORCE] (EGMStop).

    PERS wobjdata dpc_wobj := [FALSE, TRUE, "", [[800, -300, -400], [1, 0, 0, 0]], [[0, 0, 0], [1, 0, 0, 0]]];
    PERS tooldata dpc_tool := [TRUE, [[0, 0, 200], [1, 0, 0, 0]], [5, [0, 0, 100], [1, 0, 0, 0], 0, 0, 0]];
    CONST num DPC_PORT := 1025;

    VAR socketdev server;
    VAR socketdev client;
    VAR egmident egm_id;
    VAR egmstate egm_state;
    VAR string buffer := "";
    VAR bool tracking := FALSE;
    ! convergence band (egm_minmax) and the EGM frames: corrections and sensor in the work object
    CONST egm_minmax egm_lin := [-0.02, 0.02];
    CONST egm_minmax egm_rot := [-0.02, 0.02];
    CONST pose egm_corr_frame := [[0, 0, 0], [1, 0, 0, 0]];
    CONST pose egm_sens_frame := [[0, 0, 0], [1, 0, 0, 0]];

    PROC main()
        VAR string cmd;
        VAR num seq;
        SocketCreate server;
        SocketBind server, "0.0.0.0", DPC_PORT;
        SocketListen server;
        WHILE TRUE DO
            SocketAccept server, client \Time:=WAIT_MAX;
            buffer := "";
            WHILE TRUE DO
                IF NOT NextNum(seq) GOTO closed;
                IF NOT NextWord(cmd) GOTO closed;
                Execute seq, cmd;
            ENDWHILE
            closed:
            IF tracking THEN
                EGMStop egm_id, EGM_STOP_HOLD;
                tracking := FALSE;
            ENDIF
            SocketClose client;
        ENDWHILE
    ERROR
        IF ERRNO = ERR_SOCK_CLOSED OR ERRNO = ERR_SOCK_TIMEOUT THEN
            buffer := "";
            RETRY;
        ENDIF
    ENDPROC

    PROC Execute(num seq, string cmd)
        VAR num v{6};
        VAR robtarget target;
        VAR jointtarget jt;
        VAR string word;
        TEST cmd
        CASE "HELLO":
            SkipLine;
            Reply seq, "OK 1 " + GetSysInfo(\SerialNo);
        CASE "POSE":
            IF NOT NextWord(word) RETURN;
            SkipLine;
            IF word = "FLANGE" THEN
                ReplyPose seq, CRobT(\Tool:=tool0 \WObj:=dpc_wobj);
            ELSE
                ReplyPose seq, CRobT(\Tool:=dpc_tool \WObj:=dpc_wobj);
            ENDIF
        CASE "MOVE_TO":
            IF NOT NextPose(v) RETURN;
            target := CRobT(\Tool:=dpc_tool \WObj:=dpc_wobj);
            target.trans := [v{1}, v{2}, v{3}];
            target.rot := OrientZYX(v{4}, v{5}, v{6});
            ConfL \Off;
            MoveJ target, v500, fine, dpc_tool \WObj:=dpc_wobj;
            Reply seq, "OK";
        CASE "MOVE_TOOL":
            IF NOT NextPose(v) RETURN;
            target := RelTool(CRobT(\Tool:=dpc_tool \WObj:=dpc_wobj), v{1}, v{2}, v{3} \Rz:=v{4} \Ry:=v{5} \Rx:=v{6});
            MoveL target, v100, fine, dpc_tool \WObj:=dpc_wobj;
            Reply seq, "OK";
        CASE "SET_TCP":
            IF NOT NextPose(v) RETURN;
            dpc_tool.tframe.trans := [v{1}, v{2}, v{3}];
            dpc_tool.tframe.rot := OrientZYX(v{4}, v{5}, v{6});
            Reply seq, "OK";
        CASE "JOG":
            SkipLine;
            TPWrite "dpc: jog the tool to the target, then press OK";
            TPReadFK reg1, "dpc: at the target?", "OK", stEmpty, stEmpty, stEmpty, stEmpty;
            Reply seq, "OK";
        CASE "TRACK_START":
            SkipLine;
            EGMReset egm_id;
            EGMGetId egm_id;
            egm_state := EGMGetState(egm_id);
            IF egm_state <= EGM_STATE_CONNECTED THEN
                ! the UC device "UCdevice" is the transmission protocol of EGM_SIO.cfg
                EGMSetupUC ROB_1, egm_id, "default", "UCdevice" \Pose \CommTimeout:=1;
            ENDIF
            EGMActPose egm_id \Tool:=dpc_tool \WObj:=dpc_wobj, egm_corr_frame, EGM_FRAME_WOBJ,
                egm_sens_frame, EGM_FRAME_WOBJ
                \x:=egm_lin \y:=egm_lin \z:=egm_lin \rx:=egm_rot \ry:=egm_rot \rz:=egm_rot
                \LpFilter:=20 \SampleRate:=4 \MaxPosDeviation:=20 \MaxSpeedDeviation:=25;
            EGMRunPose egm_id, EGM_STOP_HOLD \x \y \z \Rx \Ry \Rz \CondTime:=1E6 \RampInTime:=0.05
                \PosCorrGain:=1 \NoWaitCond;
            tracking := TRUE;
            Reply seq, "OK";
        CASE "REACH":
            ! follow_path's reach check: the joints of the pose, or a motion error (ERR 4)
            IF NOT NextPose(v) RETURN;
            target := CRobT(\Tool:=dpc_tool \WObj:=dpc_wobj);
            target.trans := [v{1}, v{2}, v{3}];
            target.rot := OrientZYX(v{4}, v{5}, v{6});
            jt := CalcJointT(target, dpc_tool \WObj:=dpc_wobj);
            Reply seq, "OK";
        CASE "PATH_STREAM":
            ! follow_path: the PC streams the path's poses plus its corrections (EGM pose
            ! mode, not EGMActMove/EGMMoveL path correction: see the plugin's README). The
            ! arguments: \MaxSpeedDeviation (the path's speed plus the correction's rate,
            ! mm/s), the orientation rate (deg/s; the emulator's, RAPID has one argument)
            ! and \MaxPosDeviation (the path's extent from its start, mm).
            IF NOT NextNum(v{1}) RETURN;
            IF NOT NextNum(v{2}) RETURN;
            IF NOT NextNum(v{3}) RETURN;
            SkipLine;
            EGMReset egm_id;
            EGMGetId egm_id;
            egm_state := EGMGetState(egm_id);
            IF egm_state <= EGM_STATE_CONNECTED THEN
                EGMSetupUC ROB_1, egm_id, "default", "UCdevice" \Pose \CommTimeout:=1;
            ENDIF
            EGMActPose egm_id \Tool:=dpc_tool \WObj:=dpc_wobj, egm_corr_frame, EGM_FRAME_WOBJ,
                egm_sens_frame, EGM_FRAME_WOBJ
                \x:=egm_lin \y:=egm_lin \z:=egm_lin \rx:=egm_rot \ry:=egm_rot \rz:=egm_rot
                \LpFilter:=20 \SampleRate:=4 \MaxPosDeviation:=v{3} \MaxSpeedDeviation:=v{1};
            EGMRunPose egm_id, EGM_STOP_HOLD \x \y \z \Rx \Ry \Rz \CondTime:=1E6 \RampInTime:=0.05
                \PosCorrGain:=1 \NoWaitCond;
            tracking := TRUE;
            Reply seq, "OK";
        CASE "PATH_END":
            ! the path's end (the PC waited for it), or FORCE: stop on the path now; both
            ! hold where EGM is (the PC froze its target before a FORCE)
            SkipLine;
            IF tracking THEN
                EGMStop egm_id, EGM_STOP_HOLD;
                tracking := FALSE;
            ENDIF
            Reply seq, "OK";
        CASE "TRACK_STOP":
            SkipLine;
            IF tracking THEN
                EGMStop egm_id, EGM_STOP_HOLD;
                tracking := FALSE;
            ENDIF
            Reply seq, "OK";
        CASE "STATUS":
            SkipLine;
            IF tracking THEN
                Reply seq, "OK TRACKING -";
            ELSE
                Reply seq, "OK IDLE -";
            ENDIF
        CASE "BYE":
            SkipLine;
            Reply seq, "OK";
        DEFAULT:
            SkipLine;
            Reply seq, "ERR 2 unknown command";
        ENDTEST
    ERROR
        ! a motion error (unreachable, joint limit; CalcJointT of REACH): refuse, keep serving
        Reply seq, "ERR 4 out of reach or motion error " + NumToStr(ERRNO, 0);
        SkipLine;
        TRYNEXT;
    ENDPROC

    ! --- the line reader: RAPID strings hold 80 characters, a request line may be longer,
    ! so tokens are taken one by one from a buffer refilled from the socket.

    FUNC bool Fill()
        VAR string more;
        IF StrLen(buffer) > 40 RETURN TRUE;
        SocketReceive client \Str:=more \ReadNoOfBytes:=40 \Time:=WAIT_MAX;
        buffer := buffer + more;
        RETURN TRUE;
    ERROR
        RETURN FALSE;
    ENDFUNC

    FUNC bool NextWord(INOUT string word)
        VAR num i;
        IF NOT Fill() RETURN FALSE;
        ! skip blanks
        WHILE StrLen(buffer) > 0 AND StrPart(buffer, 1, 1) = " " DO
            buffer := StrPart(buffer, 2, StrLen(buffer) - 1);
        ENDWHILE
        i := StrFind(buffer, 1, " " + "\0A");
        IF i > StrLen(buffer) RETURN FALSE;
        word := StrPart(buffer, 1, i - 1);
        buffer := StrPart(buffer, i, StrLen(buffer) - i + 1);
        RETURN TRUE;
    ENDFUNC

    FUNC bool NextNum(INOUT num value)
        VAR string word;
        IF NOT NextWord(word) RETURN FALSE;
        RETURN StrToVal(word, value);
    ENDFUNC

    FUNC bool NextPose(INOUT num v{*})
        FOR i FROM 1 TO 6 DO
            IF NOT NextNum(v{i}) RETURN FALSE;
        ENDFOR
        SkipLine;
        RETURN TRUE;
    ENDFUNC

    PROC SkipLine()
        VAR num i;
        i := StrFind(buffer, 1, "\0A");
        WHILE i > StrLen(buffer) DO
            buffer := "";
            IF NOT Fill() RETURN;
            i := StrFind(buffer, 1, "\0A");
        ENDWHILE
        buffer := StrPart(buffer, i + 1, StrLen(buffer) - i);
    ENDPROC

    PROC Reply(num seq, string text)
        SocketSend client \Str:=NumToStr(seq, 0) + " " + text + "\0A";
    ENDPROC

    PROC ReplyPose(num seq, robtarget p)
        VAR num a;
        VAR num b;
        VAR num c;
        a := EulerZYX(\Z, p.rot);
        b := EulerZYX(\Y, p.rot);
        c := EulerZYX(\X, p.rot);
        ! two sends: one string of six numbers may exceed 80 characters
        SocketSend client \Str:=NumToStr(seq, 0) + " OK " + NumToStr(p.trans.x, 4) + " "
            + NumToStr(p.trans.y, 4) + " " + NumToStr(p.trans.z, 4) + " ";
        SocketSend client \Str:=NumToStr(a, 4) + " " + NumToStr(b, 4) + " " + NumToStr(c, 4) + "\0A";
    ENDPROC
ENDMODULE
